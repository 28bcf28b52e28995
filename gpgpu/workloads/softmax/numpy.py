"""softmax baseline: NumPy in float32, the textbook steps (x - max, exp, / sum) into preallocated
buffers. CuPy runs the same steps (cupy.py)."""

from __future__ import annotations

import numpy as np

from gpgpu.workloads.spec import Cell, Launch

CALL = "x - x.max(1), exp, / sum(1) in float32"


class LibrarySoftmax:
    """The steps with `xp` (numpy or cupy) into `out`, no temporaries beyond the row statistics."""

    def __init__(self, xp, x):
        self.xp, self.x = xp, x
        self.out = xp.full(x.shape, xp.nan, dtype=xp.float32)

    def __call__(self, x=None) -> None:
        xp, x, out = self.xp, self.x if x is None else x, self.out
        xp.subtract(x, x.max(axis=1, keepdims=True), out=out)
        xp.exp(out, out=out)
        out /= out.sum(axis=1, keepdims=True)


def setup(cell: Cell, device, inputs: dict) -> Launch:
    softmax = LibrarySoftmax(np, inputs["x"])

    def run() -> None:
        with np.errstate(over="ignore"):  # x - max overflows to -inf for values 3e38 apart: exp gives 0
            softmax()

    # the library's summation order is its own: bounded by the serial chain C, exp by 4 ulp
    return Launch(run=run, outputs=lambda: {"y": softmax.out.copy()}, launch_shape={"call": f"numpy: {CALL}"},
                  check_context={"serial_chain": cell.p["cols"]})


IMPLEMENTATIONS = {"library": setup}
