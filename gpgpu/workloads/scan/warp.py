"""scan in NVIDIA Warp (kernels/scan/scan_warp.py), on the launch geometry every language shares.

Warp runs a CPU kernel on one thread (effective block_dim 1): the tile variants scan each block
on that thread, and local_size means nothing there (the harness runs the first value swept)."""

from __future__ import annotations

import numpy as np

from gpgpu.backends import kernelsrc, occupancy
from gpgpu.errors import Skip
from gpgpu.workloads.scan.geometry import Plan, check_launch, plan
from gpgpu.workloads.spec import Cell, Launch

KERNELS = "scan/scan_warp.py"
WARP_SIZE = 32


def setup(cell: Cell, device, inputs: dict) -> Launch:
    kernels = kernelsrc.warp_module(KERNELS)
    info, x_host = device.info, inputs["x"]
    pl = plan(cell)
    block_dim = device.effective_block_dim(pl.local_size)
    if info.kind != "cpu":
        check_launch(cell, pl, info.max_work_group_size, info.local_mem_bytes, "Warp's CUDA block limit")
    dtype = "uint32" if x_host.dtype == np.uint32 else "float32"
    x = device.input_buffer(x_host, cell.p["host_memory"])
    out = device.empty(x_host.shape, x_host.dtype)
    out.fill_(poison(x_host.dtype))  # an element nobody writes fails the check
    commands = STEPS[cell.variant](device, kernels, pl, x.arg, out, x_host.dtype, dtype)

    def run() -> None:
        for command in commands:
            command()

    def end_to_end() -> None:
        x.upload()
        run()
        device.download(out, x_host.shape, x_host.dtype)

    shared = 4 * pl.block if cell.variant != "chunked" else 0  # the block's tile (an estimate)
    return Launch(
        run=run,
        outputs=lambda: {"out": device.download(out, x_host.shape, x_host.dtype)},
        end_to_end=end_to_end,
        own_traffic=pl.own_traffic,
        occupancy=occupancy.describe(info, pl.local_size, None, shared, block_dim=block_dim,
                                     shared_bytes_source="estimate"),
        launch_shape={**pl.launch_shape(), "block_dim": block_dim},
        check_context={"serial_chain": serial_chain(cell, pl, block_dim)},
    )


def poison(dtype) -> float | int:
    return 0xFFFFFFFF if np.dtype(dtype) == np.uint32 else float("nan")


def serial_chain(cell: Cell, pl: Plan, block_dim: int) -> int:
    """The plan's chain, or on one thread (CPU) a tile scan's: the whole block in a row."""
    if block_dim == 1 and cell.variant != "chunked":
        return pl.serial_chain + len(pl.levels) * pl.block
    return pl.serial_chain


def _levels(device, pl: Plan, x, out, np_dtype) -> tuple[list, list]:
    ins, outs = [x], [out]
    for size in pl.levels[1:]:
        ins.append(device.empty((size,), np_dtype))
        outs.append(device.empty((size,), np_dtype))
    return ins, outs


def tile_three_phase(device, kernels, pl: Plan, x, out, np_dtype, dtype) -> list:
    scan_blocks = kernels.block_scan_kernel(pl.block, dtype)
    add_offsets = kernels.add_offsets_kernel(pl.block, dtype)
    ins, outs = _levels(device, pl, x, out, np_dtype)
    sink = device.empty((1,), np_dtype)
    commands = []
    for level, size in enumerate(pl.levels):
        sums = ins[level + 1] if level + 1 < len(ins) else sink
        commands.append(device.launch(scan_blocks, [-(-size // pl.block)], [ins[level], outs[level], sums],
                                      block_dim=pl.local_size, tiled=True).launch)
    for level in range(len(pl.levels) - 2, -1, -1):
        size = pl.levels[level]
        commands.append(device.launch(add_offsets, size, [outs[level], outs[level + 1], size],
                                      block_dim=256).launch)
    return commands


def chunked(device, kernels, pl: Plan, x, out, np_dtype, dtype) -> list:
    chunk_sums, scan_chunks = kernels.chunk_kernels(dtype)
    ins, outs = _levels(device, pl, x, out, np_dtype)
    zero = device.empty((1,), np_dtype)
    zero.zero_()
    commands = []
    for level in range(len(pl.levels) - 1):
        commands.append(device.launch(chunk_sums, pl.levels[level + 1],
                                      [ins[level], ins[level + 1], pl.levels[level], pl.items],
                                      block_dim=pl.local_size).launch)
    commands.append(device.launch(scan_chunks, 1, [ins[-1], outs[-1], zero, pl.levels[-1], pl.items],
                                  block_dim=pl.local_size).launch)
    for level in range(len(pl.levels) - 2, -1, -1):
        commands.append(device.launch(scan_chunks, pl.levels[level + 1],
                                      [ins[level], outs[level], outs[level + 1], pl.levels[level], pl.items],
                                      block_dim=pl.local_size).launch)
    return commands


def lookback(device, kernels, pl: Plan, x, out, np_dtype, dtype) -> list:
    """One pass; the block-status words are cleared first, inside the timed scan."""
    blocks = pl.blocks
    state = device.empty((blocks + 1,), np.uint32)
    aggregates, prefixes = device.empty((blocks,), np_dtype), device.empty((blocks,), np_dtype)
    scan = device.launch(kernels.lookback_kernel(pl.block, dtype), [blocks], [x, out, state, aggregates, prefixes],
                         block_dim=pl.local_size, tiled=True)
    return [state.zero_, scan.launch]


STEPS = {"subgroup": tile_three_phase, "chunked": chunked, "decoupled-lookback": lookback}
def setup_library(cell: Cell, device, inputs: dict) -> Launch:
    """warp.utils.array_scan (CUB on CUDA, a serial loop on the CPU), exclusive."""
    import warp as wp

    x_host = inputs["x"]
    if x_host.dtype == np.uint32:
        raise Skip("warp.utils.array_scan scans int32 and float32 arrays only, not uint32 counts")
    x = device.input_buffer(x_host, cell.p["host_memory"])
    out = device.empty(x_host.shape, x_host.dtype)
    out.fill_(poison(x_host.dtype))

    def run() -> None:
        wp.utils.array_scan(x.arg, out, inclusive=False)

    def end_to_end() -> None:
        x.upload()
        run()
        device.download(out, x_host.shape, x_host.dtype)

    return Launch(run=run, outputs=lambda: {"out": device.download(out, x_host.shape, x_host.dtype)},
                  end_to_end=end_to_end, launch_shape={"call": "warp.utils.array_scan(inclusive=False)"},
                  check_context={"serial_chain": cell.p["n"]})


IMPLEMENTATIONS = {**{name: setup for name in STEPS}, "library": setup_library}
UNSUPPORTED = {"blelloch-local": "Warp has no addressable shared memory in SIMT kernels, so the hand-written "
                                 "Blelloch tree is not expressible; Warp's block scan is the tile scan (the "
                                 "subgroup variant)"}
