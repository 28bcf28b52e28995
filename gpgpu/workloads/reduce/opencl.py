"""reduce in OpenCL C (kernels/reduce/reduce.cl)."""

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
    vector_width,
)
from gpgpu.workloads.reduce.host import kernel_launch
from gpgpu.workloads.spec import Cell, Launch

KERNEL_FILE = "reduce/reduce.cl"
PASS1 = {"atomic": "reduce_atomic", "tree-local": "reduce_tree", "coarsened": "reduce_coarse",
         "vec4": "reduce_vec4", "subgroup": "reduce_subgroup", "private": "reduce_private",
         "compensated": "reduce_compensated"}
PASS2 = {"compensated": "reduce_compensated_pairs"}  # the others fold plain partials


def setup(cell: Cell, device, inputs: dict) -> Launch:
    p, info = cell.p, device.info
    require_vector_width(cell, (4, 8, 16), "the kernel loads float4, float8 or float16")
    pl = plan(cell)
    use_subgroups = subgroup_mode(cell, device, pl) if cell.variant == "subgroup" else 0
    require_local_size(pl.local_size, info.max_work_group_size, "the device's max work-group size")
    options = defines(cell, pl, use_subgroups)
    if device.is_nvidia and (cell.variant == "atomic" or p.get("finish") == "atomic"):
        options["NV_FLOAT_ATOMICS"] = 1  # hardware float adds, not a compare-and-swap loop
    if cell.variant == "tree-local":  # scratch[LOCAL_SIZE] plus the local_extra pad, against the device
        require_local_memory(cell, 4 * pl.local_size, info.local_mem_bytes, "CL_DEVICE_LOCAL_MEM_SIZE")
        if local_extra_words(cell):
            options["LOCAL_EXTRA_WORDS"] = local_extra_words(cell)
    built = device.build(KERNEL_FILE, options)
    pass1 = built.kernel(PASS1[cell.variant])
    report = device.kernel_report(built, PASS1[cell.variant])
    require_local_size(pl.local_size, report["max_work_group_size"], "this kernel's work-group limit")

    require_compensable(cell)
    x = device.input_buffer(inputs["x"], p["host_memory"])
    y = device.input_buffer(inputs["y"], p["host_memory"]) if "y" in inputs else x
    out = device.empty(1, np.float32)
    pair_floats = 2 if cell.variant == "compensated" else 1  # (sum, error) pairs
    partials = device.empty(max(pl.partials, 1) * pair_floats, np.float32)
    device.fill(out, np.nan, 1)  # poisoned: a kernel that writes nothing fails
    device.fill(partials, np.nan, max(pl.partials, 1) * pair_floats)

    elements = p["n"] // vector_width(cell)
    target = partials if pl.partials else out
    # the vector kernels take whole vectors and the float count (their tail is scalar)
    tail = (np.uint32(p["n"]),) if cell.variant in ("vec4", "private") else ()
    args = (x.arg, y.arg, target, np.uint32(elements), *tail)
    finish = built.kernel(PASS2.get(cell.variant, "reduce_partials")) if pl.partials else None
    q = device.queue

    def run():
        first = pass1(q, (pl.global_size,), (pl.local_size,), *args)
        if finish is None:
            return first
        return [first, finish(q, (pl.local_size,), (pl.local_size,), partials, out, np.uint32(pl.partials))]

    reported = {k: v for k, v in report.items() if k not in ("registers", "local_mem_bytes")}
    return kernel_launch(device, cell, pl, x, y, out, run,
                         occupancy.describe(info, pl.local_size, report.get("registers"),
                                            report["local_mem_bytes"], **reported))


def subgroup_mode(cell: Cell, device, pl: Plan) -> int:
    """1: cl_khr_subgroups; 2: NVIDIA's warp shuffle by inline PTX; otherwise skip."""
    if device.info.features.get("subgroups"):
        return 1
    if device.is_nvidia:
        if pl.local_size % 32:
            raise Skip(f"the PTX warp-shuffle reduction needs local_size % 32 == 0, got {pl.local_size}")
        return 2
    raise Skip(f"{device.info.name} has no cl_khr_subgroups")


IMPLEMENTATIONS = {name: setup for name in PASS1}
UNSUPPORTED: dict[str, str] = {}
