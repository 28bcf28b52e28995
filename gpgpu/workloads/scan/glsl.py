"""scan in GLSL compute (kernels/scan/scan.comp): the passes of scan.cl, one shader per entry,
on the launch geometry every language shares."""

from __future__ import annotations

from typing import Any, Callable

import numpy as np

from gpgpu.backends import occupancy
from gpgpu.errors import Skip
from gpgpu.workloads.scan.geometry import Plan, check_launch, defines, plan
from gpgpu.workloads.spec import Cell, Launch

KERNEL_FILE = "scan/scan.comp"
ADD_GROUP = 256  # work-group of the element-wise add_offsets pass


def setup(cell: Cell, device, inputs: dict) -> Launch:
    info, x_host = device.info, inputs["x"]
    pl = plan(cell)
    shared = check_launch(cell, pl, info.max_work_group_size, info.local_mem_bytes,
                          "GL_MAX_COMPUTE_WORK_GROUP_INVOCATIONS")
    if cell.variant == "decoupled-lookback" and info.features.get("loop_limit"):
        raise Skip(f"{info.name} ends every shader loop after {info.features['loop_limit']} iterations, so a "
                   "block cannot wait for the block before it: the single-pass look-back cannot run there")
    use_subgroups = int(cell.variant == "subgroup")
    if use_subgroups and not info.features.get("subgroups"):
        raise Skip(f"{info.name} has no GL_KHR_shader_subgroup arithmetic in compute shaders")
    base = defines(cell, pl, use_subgroups)

    def shader(entry: str, local_size: int = pl.local_size, shared_bytes: int = 0):
        return device.build(KERNEL_FILE, {**base, "LOCAL_SIZE": local_size, entry: 1}, shared_bytes)

    x = device.input_buffer(x_host, cell.p["host_memory"])
    device.check_storage(x_host.nbytes, "the output")
    out = device.empty(x_host.shape, x_host.dtype)
    device.fill_uint(out, 0xFFFFFFFF, x_host.size)  # poisoned: NaN floats, an impossible count
    steps, first = STEPS[cell.variant](device, shader, shared, pl, x.arg, out, x_host.dtype)

    def run() -> None:
        for step in steps:
            step()
            device.barrier()  # the next pass reads what this one wrote

    def end_to_end() -> None:
        x.upload()
        run()
        device.download(out, x_host.shape, x_host.dtype)

    report = device.kernel_report(first)
    return Launch(
        run=run,
        outputs=lambda: {"out": device.download(out, x_host.shape, x_host.dtype)},
        end_to_end=end_to_end,
        own_traffic=pl.own_traffic,
        occupancy=occupancy.describe(info, pl.local_size, None, shared,
                                     **{k: v for k, v in report.items() if k != "shared_bytes"}),
        launch_shape={**pl.launch_shape(), "use_subgroups": use_subgroups,
                      "dispatch": list(device.grid(pl.blocks if cell.variant != "chunked" else
                                                   -(-pl.blocks // pl.local_size)))},
        check_context={"serial_chain": pl.serial_chain},
    )


def _levels(device, pl: Plan, x, out, dtype) -> tuple[list, list]:
    ins, outs = [x], [out]
    for size in pl.levels[1:]:
        ins.append(device.empty((size,), dtype))
        outs.append(device.empty((size,), dtype))
    return ins, outs


def three_phase(device, shader, shared: int, pl: Plan, x, out, dtype) -> tuple[list[Callable], Any]:
    scan_blocks = shader("KERNEL_SCAN_BLOCKS", shared_bytes=shared)
    add_offsets = shader("KERNEL_ADD_OFFSETS", local_size=ADD_GROUP)
    ins, outs = _levels(device, pl, x, out, dtype)
    sink = device.empty((1,), dtype)
    steps = []
    for level, size in enumerate(pl.levels):
        sums = ins[level + 1] if level + 1 < len(ins) else sink
        steps.append(lambda s=size, a=ins[level], b=outs[level], c=sums:
                     scan_blocks.dispatch(-(-s // pl.block), {0: a, 1: b, 2: c}, n=s))
    for level in range(len(pl.levels) - 2, -1, -1):
        size = pl.levels[level]
        steps.append(lambda s=size, b=outs[level], c=outs[level + 1]:
                     add_offsets.dispatch(-(-s // ADD_GROUP), {1: b, 2: c}, n=s))
    return steps, scan_blocks


def chunked(device, shader, shared: int, pl: Plan, x, out, dtype) -> tuple[list[Callable], Any]:
    chunk_sums, scan_chunks = shader("KERNEL_CHUNK_SUMS"), shader("KERNEL_SCAN_CHUNKS")
    ins, outs = _levels(device, pl, x, out, dtype)
    zero = device.empty((1,), dtype)
    device.fill_uint(zero, 0, 1)  # the top level starts from 0 (0.0 and 0u share their bits)
    ls, steps = pl.local_size, []
    for level in range(len(pl.levels) - 1):
        chunks = pl.levels[level + 1]
        steps.append(lambda c=chunks, a=ins[level], b=ins[level + 1], s=pl.levels[level]:
                     chunk_sums.dispatch(-(-c // ls), {0: a, 2: b}, n=s))
    steps.append(lambda a=ins[-1], b=outs[-1], s=pl.levels[-1]: scan_chunks.dispatch(1, {0: a, 1: b, 2: zero}, n=s))
    for level in range(len(pl.levels) - 2, -1, -1):
        chunks = pl.levels[level + 1]
        steps.append(lambda c=chunks, a=ins[level], b=outs[level], o=outs[level + 1], s=pl.levels[level]:
                     scan_chunks.dispatch(-(-c // ls), {0: a, 1: b, 2: o}, n=s))
    return steps, chunk_sums


def lookback(device, shader, shared: int, pl: Plan, x, out, dtype) -> tuple[list[Callable], Any]:
    """One pass; the block-status words are cleared first, inside the timed scan."""
    kernel = shader("KERNEL_LOOKBACK", shared_bytes=shared + 8)
    blocks = pl.blocks
    state = device.empty((blocks + 1,), np.uint32)
    aggregates, prefixes = device.empty((blocks,), np.uint32), device.empty((blocks,), np.uint32)  # value bits
    clear = lambda: device.fill_uint(state, 0, blocks + 1)  # noqa: E731
    scan = lambda: kernel.dispatch(blocks, {0: x, 1: out, 3: state, 4: aggregates, 5: prefixes},  # noqa: E731
                                   n=pl.levels[0])
    return [clear, scan], kernel


STEPS = {"blelloch-local": three_phase, "subgroup": three_phase, "chunked": chunked,
         "decoupled-lookback": lookback}
IMPLEMENTATIONS = {name: setup for name in STEPS}
