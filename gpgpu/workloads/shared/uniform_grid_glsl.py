"""The uniform grid's build in GLSL compute (kernels/shared/uniform_grid.comp, included by the
workload's shader file, one entry per pass): the passes of uniform_grid_opencl, a memory barrier
between passes that read what the one before wrote."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from gpgpu.workloads.shared import SCAN_BLOCK, SCAN_LOCAL, scan_levels

SCAN_SHARED = 4 * (SCAN_BLOCK + SCAN_BLOCK // 32 + SCAN_LOCAL + 1)  # the scan entry's shared bytes


@dataclass
class GridBuffers:
    """What the build writes (order: n uint32, stable by cell id; cell_start: cells + 1 uint32
    offsets, cell_start[cells] = n), its scratch and its shaders."""

    order: Any
    cell_start: Any
    count: Any
    cell_of: Any
    slot_of: Any
    unsorted: Any
    cells: int = 0
    levels: tuple = ()
    scan_in: list = field(default_factory=list)
    scan_out: list = field(default_factory=list)
    sink: Any = None
    shaders: dict = field(default_factory=dict)


def grid_buffers(device, n: int, cells: int, shader: Callable[..., Any]) -> GridBuffers:
    """The buffers and shaders of the build; `shader(entry, shared_bytes)` builds one entry of the
    workload's shader file."""
    n = max(n, 1)
    device.check_storage(4 * (cells + 1), "the grid's cell offsets")
    grid = GridBuffers(device.empty((n,), np.uint32), device.empty((cells + 1,), np.uint32),
                       device.empty((cells + 1,), np.uint32), device.empty((n,), np.uint32),
                       device.empty((n,), np.uint32), device.empty((n,), np.uint32),
                       cells=cells, levels=scan_levels(cells))
    for size in grid.levels[1:]:
        grid.scan_in.append(device.empty((size,), np.uint32))
        grid.scan_out.append(device.empty((size,), np.uint32))
    grid.sink = device.empty((1,), np.uint32)
    grid.shaders = {"count": shader("KERNEL_GRID_COUNT"), "scatter": shader("KERNEL_SCATTER"),
                    "rank": shader("KERNEL_RANK"), "scan": shader("KERNEL_SCAN_BLOCKS", SCAN_SHARED),
                    "add": shader("KERNEL_ADD_OFFSETS")}
    return grid


def build_sorted_grid(device, groups: int, bind_params: Callable[[], None], pos, grid: GridBuffers) -> None:
    """Dispatch the build from positions `pos` into grid.order and grid.cell_start; `groups` is
    the particle passes' work-group count, `bind_params()` binds the workload's parameter block."""
    s = grid.shaders
    device.fill_uint(grid.count, 0, grid.cells + 1)
    bind_params()
    s["count"].dispatch(groups, {0: pos, 5: grid.count, 6: grid.cell_of, 7: grid.slot_of})
    device.barrier()
    ins, outs = [grid.count, *grid.scan_in], [grid.cell_start, *grid.scan_out]
    for level, size in enumerate(grid.levels):
        sums = ins[level + 1] if level + 1 < len(ins) else grid.sink
        s["scan"].dispatch(-(-size // SCAN_BLOCK), {0: ins[level], 1: outs[level], 2: sums}, n=size)
        device.barrier()
    for level in range(len(grid.levels) - 2, -1, -1):
        size = grid.levels[level]
        s["add"].dispatch(-(-size // SCAN_LOCAL), {1: outs[level], 2: outs[level + 1]}, n=size)
        device.barrier()
    bind_params()
    s["scatter"].dispatch(groups, {4: grid.unsorted, 5: grid.cell_start, 6: grid.cell_of, 7: grid.slot_of})
    device.barrier()
    s["rank"].dispatch(groups, {4: grid.unsorted, 5: grid.cell_start, 6: grid.cell_of, 7: grid.order})
    device.barrier()


def download(device, grid: GridBuffers, n: int) -> dict[str, np.ndarray]:
    return {"order": device.download(grid.order, (max(n, 1),), np.uint32)[:n],
            "cell_start": device.download(grid.cell_start, (grid.cells + 1,), np.uint32)}
