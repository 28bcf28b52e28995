"""Ceilings in OpenCL C (kernels/ceiling/ceiling.cl)."""

from __future__ import annotations

import numpy as np

from gpgpu.backends import occupancy
from gpgpu.workloads.ceiling import defines, fma_groups, input_strategy, set_items, stream_groups, working_set_of
from gpgpu.workloads.common import require_local_size
from gpgpu.workloads.spec import Cell, Launch

REUSE = 6  # inputs, outputs and host copies of two working-set sizes, kept between ceiling cells


def setup(cell: Cell, device, inputs: dict) -> Launch:
    p, info = cell.p, device.info
    ls = p["local_size"]
    require_local_size(ls, info.max_work_group_size, "the device's max work-group size")
    built = device.build("ceiling/ceiling.cl", defines(cell))
    name = f"ceiling_{cell.variant}"
    kernel = built.kernel(name)
    report = device.kernel_report(built, name)
    # ceiling inputs depend on n alone (seeded), so consecutive ceiling cells share the upload
    x = device.reuse(("ceiling-x", p["n"]), lambda: device.input_buffer(inputs["x"], input_strategy(info)),
                     keep=REUSE)
    q = device.queue
    if cell.variant == "fma":
        groups, count, args = fma_groups(cell), p["n"], (np.uint32(p["n"]),)
    else:
        groups = stream_groups(cell)
        args = (np.uint32(p["n"] // p["vector_width"]), np.uint32(p["passes"]), np.uint32(set_items(cell)))
        count = p["n"] if cell.variant == "copy" else groups * ls
    out = device.reuse(("ceiling-out", count), lambda: device.empty(count, np.float32), keep=REUSE)
    device.fill(out, np.nan, count)
    # one host array per size for the checks' downloads: a fresh gigabyte each time costs seconds
    host = device.reuse(("ceiling-host", count), lambda: np.empty(count, np.float32), keep=REUSE)
    run = lambda: kernel(q, (groups * ls,), (ls,), x.arg, out, *args)  # noqa: E731
    return Launch(
        run=run,
        outputs=lambda: {"result": device.download(out, (count,), np.float32, host)},
        occupancy=occupancy.describe(info, ls, report.get("registers"), report["local_mem_bytes"]),
        launch_shape={"global_size": groups * ls, "local_size": ls, "working_set_bytes": working_set_of(cell)},
    )


IMPLEMENTATIONS = {"read": setup, "copy": setup, "fma": setup}
