"""reduce in GLSL compute (kernels/reduce/reduce.comp): the variants of reduce.cl, one shader entry
per variant selected by a KERNEL_* define, on the launch geometry every language shares."""

from __future__ import annotations

import numpy as np

from gpgpu.backends import occupancy
from gpgpu.errors import Skip
from gpgpu.workloads.common import require_local_size
from gpgpu.workloads.reduce import local_extra_words, require_local_memory
from gpgpu.workloads.reduce.geometry import (
    Plan,
    defines,
    plan,
    require_compensable,
    require_vector_width,
)
from gpgpu.workloads.reduce.host import kernel_launch
from gpgpu.workloads.spec import Cell, Launch

KERNEL_FILE = "reduce/reduce.comp"
PASS1 = {"atomic": "KERNEL_ATOMIC", "tree-local": "KERNEL_TREE", "coarsened": "KERNEL_COARSE",
         "vec4": "KERNEL_VEC4", "subgroup": "KERNEL_SUBGROUP", "private": "KERNEL_PRIVATE",
         "compensated": "KERNEL_COMPENSATED"}
PAIRS = 5  # the (sum, error) pairs of the compensated variant
VEC4_LOADS = ("vec4", "private")  # n arrives as a count of vec4s
NO_SHARED = ("atomic", "private")
NATIVE_ADD = "atomicAdd(float) (GL_NV_shader_atomic_float)"
CAS_LOOP = "atomicCompSwap loop on the float's bits"


def setup(cell: Cell, device, inputs: dict) -> Launch:
    """Build, allocate, upload and poison; return the launch (nothing here is timed)."""
    p, info = cell.p, device.info
    use_subgroups = cell.variant == "subgroup"
    if use_subgroups and not info.features.get("subgroups"):
        raise Skip(f"{info.name} has no GL_KHR_shader_subgroup arithmetic in compute shaders")
    require_vector_width(cell, (4,), "GLSL vectors have at most 4 components")
    require_compensable(cell)
    pl = plan(cell)
    ls = pl.local_size
    device.require_loop(pl.items_per_thread, "the per-work-item loop")
    require_local_size(ls, info.max_work_group_size, "GL_MAX_COMPUTE_WORK_GROUP_INVOCATIONS")
    require_local_size(ls, info.max_work_item_sizes[0], "GL_MAX_COMPUTE_WORK_GROUP_SIZE.x")
    atomic = _atomic_kind(cell, pl, info)
    base = defines(cell, pl, use_subgroups)
    shared = 0 if cell.variant in NO_SHARED else 4 * pl.local_size  # scratch[LOCAL_SIZE]
    pad = {}
    if cell.variant == "tree-local":  # plus the local_extra pad, against the driver's limit
        shared = require_local_memory(cell, shared, info.local_mem_bytes, "GL_MAX_COMPUTE_SHARED_MEMORY_SIZE")
        pad = {"LOCAL_EXTRA_WORDS": local_extra_words(cell)} if local_extra_words(cell) else {}
    pass1 = device.build(KERNEL_FILE, {**base, PASS1[cell.variant]: 1,
                                       "FLOAT_ATOMIC_ADD": int(atomic == NATIVE_ADD), **pad}, shared)
    pass2 = "KERNEL_COMPENSATED_PAIRS" if cell.variant == "compensated" else "KERNEL_PARTIALS"
    finish = (device.build(KERNEL_FILE, {**base, pass2: 1, "FLOAT_ATOMIC_ADD": 0},
                           4 * pl.local_size) if pl.partials else None)
    grid = device.grid(pl.groups)  # a launch the device cannot take is a skip, here

    x = device.input_buffer(inputs["x"], p["host_memory"])
    y = device.input_buffer(inputs["y"], p["host_memory"]) if "y" in inputs else x
    out = device.empty(1, np.float32)
    pair_floats = 2 if cell.variant == "compensated" else 1  # (sum, error) pairs
    partials = device.empty(max(pl.partials, 1) * pair_floats, np.float32)
    device.fill(out, np.nan, 1)  # poisoned: a kernel that writes nothing fails
    device.fill(partials, np.nan, max(pl.partials, 1) * pair_floats)

    elements = p["n"] // 4 if cell.variant in VEC4_LOADS else p["n"]
    target = partials if pl.partials else out

    def run() -> None:
        if cell.variant in VEC4_LOADS:  # whole vec4s at 0/1, the same buffers as floats at 3/4 (the tail)
            pass1.dispatch(pl.groups, {0: x.arg, 1: y.arg, 2: target, 3: x.arg, 4: y.arg}, n=elements,
                           n_total=p["n"])
        elif cell.variant == "compensated":
            pass1.dispatch(pl.groups, {0: x.arg, 1: y.arg, PAIRS: partials}, n=elements)
        else:
            pass1.dispatch(pl.groups, {0: x.arg, 1: y.arg, 2: target}, n=elements)
        if finish is not None:
            device.barrier()  # pass 2 reads what pass 1 wrote
            finish.dispatch(1, {0: partials, 2: out, PAIRS: partials}, n=pl.partials)

    report = device.kernel_report(pass1)
    return kernel_launch(device, cell, pl, x, y, out, run,
                         occupancy.describe(info, pl.local_size, None, shared,
                                            **{k: v for k, v in report.items() if k != "shared_bytes"}),
                         dispatch=list(grid), atomic=atomic)


def _atomic_kind(cell: Cell, pl: Plan, info) -> str | None:
    """How this launch combines into one word: None (no atomics), a native float add for sums
    where the driver has GL_NV_shader_atomic_float, else the compare-and-swap loop."""
    if pl.partials:
        return None
    if cell.p["op"] in ("sum", "dot") and info.features.get("float_atomics"):
        return NATIVE_ADD
    return CAS_LOOP


IMPLEMENTATIONS = {name: setup for name in PASS1}
UNSUPPORTED: dict[str, str] = {}
