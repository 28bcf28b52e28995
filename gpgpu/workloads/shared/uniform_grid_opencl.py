"""The uniform grid's build in OpenCL C (kernels/shared/uniform_grid.cl, included by the workload's
program): a stable counting sort of particle indices by linear cell id. Counts and slots by
atomics, an exclusive scan of the counts (scan's three-phase Blelloch kernels, for uint), the
indices scattered in slot order, then ranked by index within each cell, so the order is stable
whatever order the atomics took."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from gpgpu.errors import Skip
from gpgpu.workloads.shared import SCAN_BLOCK, SCAN_LOCAL, scan_levels


def _rounded(n: int, local: int) -> int:
    return max(1, -(-n // local)) * local


@dataclass
class GridBuffers:
    """What the build writes (order: n uint32, stable by cell id; cell_start: cells + 1 uint32
    offsets, cell_start[cells] = n) and its scratch."""

    order: Any
    cell_start: Any
    count: Any  # cells + 1 counters (the last stays 0: its scanned value is n)
    cell_of: Any
    slot_of: Any
    unsorted: Any
    cells: int = 0
    levels: tuple = ()
    scan_in: list = field(default_factory=list)  # block sums of each upper scan level
    scan_out: list = field(default_factory=list)
    sink: Any = None


def grid_buffers(device, n: int, cells: int) -> GridBuffers:
    limit = device.info.max_alloc_bytes
    if limit is not None and 4 * (cells + 1) > limit:
        raise Skip(f"the grid's cell offsets need {4 * (cells + 1) / 2**20:.4g} MiB in one buffer; "
                   f"the device allows {limit / 2**20:.4g} MiB")
    n = max(n, 1)
    grid = GridBuffers(device.empty((n,), np.uint32), device.empty((cells + 1,), np.uint32),
                       device.empty((cells + 1,), np.uint32), device.empty((n,), np.uint32),
                       device.empty((n,), np.uint32), device.empty((n,), np.uint32),
                       cells=cells, levels=scan_levels(cells))
    for size in grid.levels[1:]:
        grid.scan_in.append(device.empty((size,), np.uint32))
        grid.scan_out.append(device.empty((size,), np.uint32))
    grid.sink = device.empty((1,), np.uint32)
    return grid


def build_sorted_grid(device, built, n: int, local_size: int, params, pos, grid: GridBuffers) -> list:
    """Enqueue the build from positions `pos` into grid.order and grid.cell_start; `built` is the
    workload's program (it includes shared/uniform_grid.cl), `params` its parameter block.
    Returns the events, in order."""
    q, cells = device.queue, grid.cells
    ls, groups = local_size, _rounded(n, local_size)
    events = [device.cl.enqueue_fill_buffer(q, grid.count, np.uint32(0), 0, 4 * (cells + 1))]
    events.append(built.kernel("grid_count")(q, (groups,), (ls,), params, pos, grid.count, grid.cell_of,
                                             grid.slot_of))
    events += exclusive_scan(device, built, grid.levels, [grid.count, *grid.scan_in], [grid.cell_start, *grid.scan_out],
                             grid.sink)
    events.append(built.kernel("grid_scatter")(q, (groups,), (ls,), params, grid.cell_of, grid.slot_of,
                                               grid.cell_start, grid.unsorted))
    events.append(built.kernel("grid_rank")(q, (groups,), (ls,), params, grid.cell_of, grid.cell_start,
                                            grid.unsorted, grid.order))
    return events


def scan_buffers(device, size: int) -> tuple[tuple[int, ...], list, list, Any]:
    """Scratch of an exclusive scan of `size` uint32 values: (levels, upper inputs, upper outputs,
    the top level's sink)."""
    levels = scan_levels(size - 1)
    ins = [device.empty((s,), np.uint32) for s in levels[1:]]
    outs = [device.empty((s,), np.uint32) for s in levels[1:]]
    return levels, ins, outs, device.empty((1,), np.uint32)


def exclusive_scan(device, built, levels: tuple, ins: list, outs: list, sink) -> list:
    """Enqueue the exclusive scan ins[0] -> outs[0] (levels[0] values; the upper levels' block sums
    in ins[1:] / outs[1:]): the shared program's scan_blocks and add_offsets. Returns the events."""
    q, events = device.queue, []
    scan_blocks, add_offsets = built.kernel("scan_blocks"), built.kernel("add_offsets")
    for level, size in enumerate(levels):
        sums = ins[level + 1] if level + 1 < len(ins) else sink
        blocks = -(-size // SCAN_BLOCK)
        events.append(scan_blocks(q, (blocks * SCAN_LOCAL,), (SCAN_LOCAL,), ins[level], outs[level], sums,
                                  np.uint32(size)))
    for level in range(len(levels) - 2, -1, -1):
        size = levels[level]
        events.append(add_offsets(q, (_rounded(size, SCAN_LOCAL),), (SCAN_LOCAL,), outs[level], outs[level + 1],
                                  np.uint32(size)))
    return events


def download(device, grid: GridBuffers, n: int) -> dict[str, np.ndarray]:
    """The last build's order and cell_start (tests)."""
    return {"order": device.download(grid.order, (max(n, 1),), np.uint32)[:n],
            "cell_start": device.download(grid.cell_start, (grid.cells + 1,), np.uint32)}
