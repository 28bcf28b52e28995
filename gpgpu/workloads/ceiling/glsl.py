"""Ceilings in GLSL compute (kernels/ceiling/ceiling.comp): the read / copy / fma kernels of
ceiling.cl, one shader entry each, selected by a KERNEL_* define."""

from __future__ import annotations

import numpy as np

from gpgpu.backends import occupancy
from gpgpu.workloads.ceiling import (
    defines,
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

KERNEL_FILE = "ceiling/ceiling.comp"


def glsl_defines(cell: Cell) -> dict[str, object]:
    """ceiling.defines with the OpenCL float suffix dropped: GLSL 4.30 accepts `0.999f`, but a
    bare literal is valid in every GLSL version and means the same float."""
    out = dict(defines(cell))
    for key in ("FMA_M", "FMA_C"):
        out[key] = str(out[key]).rstrip("fF")
    return out


def setup(cell: Cell, device, inputs: dict) -> Launch:
    """Build, allocate, upload and poison; return the launch (nothing here is timed)."""
    if cell.variant == "fma":
        require_vector_width(cell, (1, 4), "the GLSL FMA chains are float or vec4")
    else:
        require_vector_width(cell, (4,), "the GLSL streams load vec4s")
    p, info = cell.p, device.info
    ls = p["local_size"]
    require_local_size(ls, info.max_work_group_size, "GL_MAX_COMPUTE_WORK_GROUP_INVOCATIONS")
    require_local_size(ls, info.max_work_item_sizes[0], "GL_MAX_COMPUTE_WORK_GROUP_SIZE.x")
    program = device.build(KERNEL_FILE, {**glsl_defines(cell), f"KERNEL_{cell.variant.upper()}": 1},
                           shared_bytes=0)
    if cell.variant == "fma":
        groups, count, elements = fma_groups(cell), p["n"], p["n"]
    else:
        groups, elements = stream_groups(cell), p["n"] // 4
        count = p["n"] if cell.variant == "copy" else groups * ls
    grid = device.grid(groups)
    # ceiling inputs depend on n alone (seeded), so consecutive ceiling cells share the upload
    x = device.reuse(("ceiling-x", p["n"]), lambda: device.input_buffer(inputs["x"], input_strategy(info)),
                     keep=REUSE)
    out = device.reuse(("ceiling-out", count), lambda: device.empty(count, np.float32), keep=REUSE)
    device.fill(out, np.nan, count)
    # one host array per size for the checks' downloads: a fresh gigabyte each time costs seconds
    host = device.reuse(("ceiling-host", count), lambda: np.empty(count, np.float32), keep=REUSE)
    passes = p.get("passes", 1)
    uniforms = {"n": elements, "passes": passes}
    if cell.variant != "fma":
        uniforms["set_items"] = set_items(cell)
    run = lambda: program.dispatch(groups, {0: x.arg, 1: out}, **uniforms)  # noqa: E731
    report = device.kernel_report(program)
    return Launch(
        run=run,
        outputs=lambda: {"result": device.download(out, (count,), np.float32, host)},
        occupancy=occupancy.describe(info, ls, None, 0,
                                     **{k: v for k, v in report.items() if k != "shared_bytes"}),
        launch_shape={"global_size": groups * ls, "local_size": ls, "dispatch": list(grid),
                      "working_set_bytes": working_set_of(cell)},
    )


IMPLEMENTATIONS = {"read": setup, "copy": setup, "fma": setup}
