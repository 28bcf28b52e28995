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
                    "rank": shader("KERNEL_RANK"), **scan_shaders(shader)}
    return grid


def build_sorted_grid(device, groups: int, bind_params: Callable[[], None], pos, grid: GridBuffers) -> None:
    """Dispatch the build from positions `pos` into grid.order and grid.cell_start; `groups` is
    the particle passes' work-group count, `bind_params()` binds the workload's parameter block."""
    s = grid.shaders
    device.fill_uint(grid.count, 0, grid.cells + 1)
    bind_params()
    s["count"].dispatch(groups, {0: pos, 5: grid.count, 6: grid.cell_of, 7: grid.slot_of})
    device.barrier()
    exclusive_scan(device, s, grid.levels, [grid.count, *grid.scan_in], [grid.cell_start, *grid.scan_out], grid.sink)
    bind_params()
    s["scatter"].dispatch(groups, {4: grid.unsorted, 5: grid.cell_start, 6: grid.cell_of, 7: grid.slot_of})
    device.barrier()
    s["rank"].dispatch(groups, {4: grid.unsorted, 5: grid.cell_start, 6: grid.cell_of, 7: grid.order})
    device.barrier()


def scan_shaders(shader: Callable[..., Any]) -> dict:
    """The scan's two entries of the workload's shader file ("scan", "add")."""
    return {"scan": shader("KERNEL_SCAN_BLOCKS", SCAN_SHARED), "add": shader("KERNEL_ADD_OFFSETS")}


def scan_buffers(device, size: int) -> tuple[tuple[int, ...], list, list, Any]:
    """Scratch of an exclusive scan of `size` uint32 values: (levels, upper inputs, upper outputs,
    the top level's sink)."""
    levels = scan_levels(size - 1)
    ins = [device.empty((s,), np.uint32) for s in levels[1:]]
    outs = [device.empty((s,), np.uint32) for s in levels[1:]]
    return levels, ins, outs, device.empty((1,), np.uint32)


def exclusive_scan(device, shaders: dict, levels: tuple, ins: list, outs: list, sink) -> None:
    """Dispatch the exclusive scan ins[0] -> outs[0] (levels[0] values; the upper levels' block
    sums in ins[1:] / outs[1:]) with the shaders of scan_shaders, a barrier after each pass."""
    for level, size in enumerate(levels):
        sums = ins[level + 1] if level + 1 < len(ins) else sink
        shaders["scan"].dispatch(-(-size // SCAN_BLOCK), {0: ins[level], 1: outs[level], 2: sums}, n=size)
        device.barrier()
    for level in range(len(levels) - 2, -1, -1):
        size = levels[level]
        shaders["add"].dispatch(-(-size // SCAN_LOCAL), {1: outs[level], 2: outs[level + 1]}, n=size)
        device.barrier()


def download(device, grid: GridBuffers, n: int) -> dict[str, np.ndarray]:
    return {"order": device.download(grid.order, (max(n, 1),), np.uint32)[:n],
            "cell_start": device.download(grid.cell_start, (grid.cells + 1,), np.uint32)}
