"""A Warp kernel that cannot compile (an undefined name): the contract test expects KernelBuildError."""

import warp as wp


@wp.kernel
def broken(out: wp.array(dtype=wp.float32)):
    i = wp.tid()
    out[i] = undefined_name * 2.0  # noqa: F821
