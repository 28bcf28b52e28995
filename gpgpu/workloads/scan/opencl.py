"""scan in OpenCL C (kernels/scan/scan.cl)."""

from __future__ import annotations

from typing import Any

import numpy as np

from gpgpu.backends import occupancy
from gpgpu.errors import Skip
from gpgpu.workloads.scan.geometry import Plan, check_launch, defines, plan
from gpgpu.workloads.spec import Cell, Launch

KERNEL_FILE = "scan/scan.cl"


def setup(cell: Cell, device, inputs: dict) -> Launch:
    info, x_host = device.info, inputs["x"]
    pl = plan(cell)
    shared = check_launch(cell, pl, info.max_work_group_size, info.local_mem_bytes, "the device's max work-group size")
    use_subgroups = subgroup_mode(cell, device) if cell.variant == "subgroup" else 0
    options = defines(cell, pl, use_subgroups)
    if device.is_nvidia:
        options["NV_DEVICE_FENCE"] = 1  # the look-back's fences at device scope (see scan.cl)
    built = device.build(KERNEL_FILE, options)
    x = device.input_buffer(x_host, cell.p["host_memory"])
    out = device.empty(x_host.shape, x_host.dtype)
    device.fill(out, np.nan, x_host.size)  # poisoned: an element nobody writes fails the check
    steps, first_kernel = STEPS[cell.variant](device, built, pl, x.arg, out, x_host.dtype)
    report = device.kernel_report(built, first_kernel)
    if report["max_work_group_size"] < pl.local_size and cell.variant != "chunked":
        raise Skip(f"local_size={pl.local_size} exceeds this kernel's limit ({report['max_work_group_size']})")

    def run():
        return [step() for step in steps]

    def end_to_end():
        x.upload()
        run()
        device.download(out, x_host.shape, x_host.dtype)

    reported = {k: v for k, v in report.items() if k not in ("registers", "local_mem_bytes")}
    return Launch(
        run=run,
        outputs=lambda: {"out": device.download(out, x_host.shape, x_host.dtype)},
        end_to_end=end_to_end,
        own_traffic=pl.own_traffic,
        occupancy=occupancy.describe(info, pl.local_size, report.get("registers"), shared, **reported),
        launch_shape={**pl.launch_shape(), "use_subgroups": use_subgroups},
        check_context={"serial_chain": pl.serial_chain},
    )


def subgroup_mode(cell: Cell, device) -> int:
    """1: cl_khr_subgroups; 2: NVIDIA's warp shuffles by inline PTX; otherwise skip."""
    if device.info.features.get("subgroups"):
        return 1
    if device.is_nvidia:
        if cell.p["local_size"] % 32:
            raise Skip(f"the PTX warp-shuffle scan needs local_size % 32 == 0, got {cell.p['local_size']}")
        return 2
    raise Skip(f"{device.info.name} has no cl_khr_subgroups")


def three_phase(device, built, pl: Plan, x, out, dtype) -> tuple[list, str]:
    """Scan each level's blocks (sums to the next level), then add each level's scanned sums
    back down: the enqueues, in order."""
    scan_blocks, add_offsets, q = built.kernel("scan_blocks"), built.kernel("add_offsets"), device.queue
    ins, outs = [x], [out]
    for size in pl.levels[1:]:
        ins.append(device.empty((size,), dtype))
        outs.append(device.empty((size,), dtype))
    sink = device.empty((1,), dtype)  # the top level's own sum: nobody reads it
    steps = []
    for level, size in enumerate(pl.levels):
        groups = -(-size // pl.block)
        sums = ins[level + 1] if level + 1 < len(ins) else sink
        steps.append(lambda s=size, g=groups, a=ins[level], b=outs[level], c=sums:
                     scan_blocks(q, (g * pl.local_size,), (pl.local_size,), a, b, c, np.uint32(s)))
    for level in range(len(pl.levels) - 2, -1, -1):
        size = pl.levels[level]
        items = -(-size // 256) * 256
        steps.append(lambda s=size, g=items, b=outs[level], c=outs[level + 1]:
                     add_offsets(q, (g,), (256,), b, c, np.uint32(s)))
    return steps, "scan_blocks"


def chunked(device, built, pl: Plan, x, out, dtype) -> tuple[list, str]:
    """Chunk sums per level up to one chunk, then each level's chunks scanned from its offsets."""
    chunk_sums, scan_chunks, q = built.kernel("chunk_sums"), built.kernel("scan_chunks"), device.queue
    ins, outs = [x], [out]
    for size in pl.levels[1:]:
        ins.append(device.empty((size,), dtype))
        outs.append(device.empty((size,), dtype))
    zero = device.empty((1,), dtype)
    device.fill(zero, 0.0, 1)  # the top level starts from 0 (0.0f and 0u share their bits)
    steps = []
    ls = pl.local_size
    for level in range(len(pl.levels) - 1):
        chunks = pl.levels[level + 1]
        steps.append(lambda c=chunks, a=ins[level], b=ins[level + 1], s=pl.levels[level]:
                     chunk_sums(q, (-(-c // ls) * ls,), (ls,), a, b, np.uint32(s)))
    steps.append(lambda a=ins[-1], b=outs[-1], s=pl.levels[-1]:
                 scan_chunks(q, (ls,), (ls,), a, b, zero, np.uint32(s)))
    for level in range(len(pl.levels) - 2, -1, -1):
        chunks = pl.levels[level + 1]
        steps.append(lambda c=chunks, a=ins[level], b=outs[level], o=outs[level + 1], s=pl.levels[level]:
                     scan_chunks(q, (-(-c // ls) * ls,), (ls,), a, b, o, np.uint32(s)))
    return steps, "scan_chunks"


def lookback(device, built, pl: Plan, x, out, dtype) -> tuple[list, str]:
    """One pass; the block-status words are cleared first, inside the timed scan (as CUB's
    single-pass scan does): a reused status would be read as already published."""
    kernel, q = built.kernel("scan_lookback"), device.queue
    blocks = pl.blocks
    state = device.empty((blocks + 1,), np.uint32)
    aggregates, prefixes = device.empty((blocks,), dtype), device.empty((blocks,), dtype)
    clear = lambda: device.cl.enqueue_fill_buffer(q, state, np.uint32(0), 0, 4 * (blocks + 1))  # noqa: E731
    scan = lambda: kernel(q, (blocks * pl.local_size,), (pl.local_size,), x, out, state,  # noqa: E731
                          aggregates, prefixes, np.uint32(pl.levels[0]))
    return [clear, scan], "scan_lookback"


STEPS: dict[str, Any] = {"blelloch-local": three_phase, "subgroup": three_phase, "chunked": chunked,
                         "decoupled-lookback": lookback}
IMPLEMENTATIONS = {name: setup for name in STEPS}
