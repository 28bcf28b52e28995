"""The uniform grid's build in NVIDIA Warp, shared by the particle workloads (particles, sph): a
stable counting sort of particle indices by linear cell id. Warp has no textual include and no
function arguments to kernels, so here the workload computes each particle's cell id in a kernel of
its own (cell_of) and these kernels take it from there: atomic slots and counts, the exclusive scan
(warp.utils.array_scan on the host side), a scatter in slot order, then a rank by index within the
cell (stable whatever order the atomics took). Host side: gpgpu/workloads/shared/uniform_grid_warp.py.
"""

import warp as wp

# no `from __future__ import annotations`: Warp reads the kernels' types from live annotations


@wp.kernel(enable_backward=False)
def grid_count(cell_of: wp.array(dtype=wp.uint32), count: wp.array(dtype=wp.uint32),
               slot_of: wp.array(dtype=wp.uint32), n: int):
    i = wp.tid()
    if i >= n:
        return
    slot_of[i] = wp.atomic_add(count, int(cell_of[i]), wp.uint32(1))


@wp.kernel(enable_backward=False)
def grid_scatter(cell_of: wp.array(dtype=wp.uint32), slot_of: wp.array(dtype=wp.uint32),
                 cell_start: wp.array(dtype=wp.uint32), unsorted: wp.array(dtype=wp.uint32), n: int):
    i = wp.tid()
    if i >= n:
        return
    unsorted[int(cell_start[int(cell_of[i])] + slot_of[i])] = wp.uint32(i)


@wp.kernel(enable_backward=False)
def grid_rank(cell_of: wp.array(dtype=wp.uint32), cell_start: wp.array(dtype=wp.uint32),
              unsorted: wp.array(dtype=wp.uint32), order: wp.array(dtype=wp.uint32), n: int):
    """Stable: a particle's rank within its cell is the number of smaller indices there."""
    i = wp.tid()
    if i >= n:
        return
    c = int(cell_of[i])
    b = int(cell_start[c])
    e = int(cell_start[c + 1])
    rank = int(0)
    for t in range(b, e):
        if int(unsorted[t]) < i:
            rank = rank + 1
    order[b + rank] = wp.uint32(i)
