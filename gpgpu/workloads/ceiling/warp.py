"""Ceilings in NVIDIA Warp (kernels/ceiling/ceiling_warp.py), the geometry of ceiling.cl.

On warp:cpu every shape of SHAPES["cpu"] runs, since items_per_thread and access change the
order one thread walks the data; local_size only sets the global size there (Warp runs a CPU
kernel on one thread), so it is recorded but has no meaning of its own. Warp and the kernels
are imported inside setup, so this module loads without Warp installed.
"""

from __future__ import annotations

import numpy as np

from gpgpu.backends import kernelsrc, occupancy
from gpgpu.workloads.ceiling import (
    FMA_C,
    FMA_ITERATIONS,
    FMA_M,
    fma_groups,
    input_strategy,
    require_vector_width,
    set_items,
    stream_groups,
    working_set_of,
)
from gpgpu.workloads.common import require_local_size
from gpgpu.workloads.spec import Cell, Launch

REUSE = 6  # inputs, outputs and host copies of two working-set sizes, kept between ceiling cells


def setup(cell: Cell, device, inputs: dict) -> Launch:
    """Allocate, upload and poison; record the launch (nothing here is timed)."""
    if cell.variant != "fma":
        require_vector_width(cell, (4,), "the Warp ceiling streams load wp.vec4 only")
    import warp as wp

    kernels = kernelsrc.warp_module("ceiling/ceiling_warp.py")

    p, info = cell.p, device.info
    ls = p["local_size"]
    if info.kind != "cpu":
        require_local_size(ls, info.max_work_group_size, "Warp's CUDA block limit")
    # ceiling inputs depend on n alone (seeded), so consecutive ceiling cells share the upload
    x = device.reuse(("ceiling-x", p["n"]), lambda: device.input_buffer(inputs["x"], input_strategy(info)),
                     keep=REUSE)
    if cell.variant == "fma":
        groups, count = fma_groups(cell), p["n"]
    else:
        groups = stream_groups(cell)
        count = p["n"] if cell.variant == "copy" else groups * ls
    global_size = groups * ls
    out = device.reuse(("ceiling-out", count), lambda: device.empty(count, np.float32), keep=REUSE)
    device.fill(out, np.nan, count)  # poisoned: an element the kernel skips fails the check
    # one host array per size for the checks' downloads: a fresh gigabyte each time costs seconds
    host = device.reuse(("ceiling-host", count), lambda: np.empty(count, np.float32), keep=REUSE)

    if cell.variant == "fma":
        kernel = kernels.fma_kernel(FMA_ITERATIONS, p["chains"], p["vector_width"], FMA_M, FMA_C)
        args = [x.arg, out, p["n"]]
    else:
        x4, contiguous = device.view(x.arg, wp.vec4), int(p["access"] == "contiguous")
        target = device.view(out, wp.vec4) if cell.variant == "copy" else out
        kernel = kernels.ceiling_copy if cell.variant == "copy" else kernels.ceiling_read
        args = [x4, target, p["n"] // 4, set_items(cell), p["items_per_thread"], contiguous, p["passes"]]
    command = device.launch(kernel, global_size, args, block_dim=ls)
    block_dim = device.effective_block_dim(ls)
    return Launch(
        run=command.launch,
        outputs=lambda: {"result": device.download(out, (count,), np.float32, host)},
        occupancy=occupancy.describe(info, ls, None, 0, block_dim=block_dim),
        launch_shape={"global_size": global_size, "local_size": ls, "block_dim": block_dim,
                      "working_set_bytes": working_set_of(cell)},
    )


IMPLEMENTATIONS = {"read": setup, "copy": setup, "fma": setup}
