"""The uniform grid's build in NVIDIA Warp (kernels/shared/uniform_grid_warp.py): the workload's own
kernel writes each particle's cell id into grid.cell_of first (Warp kernels cannot take the cell
function as an argument), then atomic slots and counts, warp.utils.array_scan (CUB on CUDA, a
serial loop on the CPU) over the counters viewed as int32 (array_scan takes int32 and float32 only;
the counts are below 2^31), a scatter in slot order and a rank by index within each cell."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable

import numpy as np

from gpgpu.backends import kernelsrc

KERNELS = "shared/uniform_grid_warp.py"


def kernels():
    return kernelsrc.warp_module(KERNELS)


@dataclass
class GridBuffers:
    """What the build writes (order: n uint32, stable by cell id; cell_start: cells + 1 uint32
    offsets, cell_start[cells] = n) and its scratch; cell_of is the workload's to fill."""

    order: Any
    cell_start: Any
    count: Any
    cell_of: Any
    slot_of: Any
    unsorted: Any
    cells: int = 0


def grid_buffers(device, n: int, cells: int) -> GridBuffers:
    n = max(n, 1)
    return GridBuffers(*(device.empty((size,), np.uint32) for size in (n, cells + 1, cells + 1, n, n, n)), cells=cells)


def build_sorted_grid(device, n: int, block_dim: int, cell_ids: Callable[[], None], grid: GridBuffers
                      ) -> list[Callable[[], None]]:
    """The build as commands to call in order; `cell_ids` is the workload's recorded launch that
    writes grid.cell_of from its positions."""
    import warp as wp

    k = kernels()
    count_i32, start_i32 = grid.count.view(wp.int32), grid.cell_start.view(wp.int32)
    count = device.launch(k.grid_count, n, [grid.cell_of, grid.count, grid.slot_of, n], block_dim)
    scatter = device.launch(k.grid_scatter, n, [grid.cell_of, grid.slot_of, grid.cell_start, grid.unsorted, n],
                            block_dim)
    rank = device.launch(k.grid_rank, n, [grid.cell_of, grid.cell_start, grid.unsorted, grid.order, n], block_dim)
    return [grid.count.zero_, cell_ids, count.launch,
            lambda: wp.utils.array_scan(count_i32, start_i32, inclusive=False), scatter.launch, rank.launch]


def download(grid: GridBuffers, n: int) -> dict[str, np.ndarray]:
    return {"order": grid.order.numpy()[:n].copy(), "cell_start": grid.cell_start.numpy().copy()}
