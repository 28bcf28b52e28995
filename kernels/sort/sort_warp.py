"""Binning particles into a uniform grid (sort by cell) in NVIDIA Warp, mirroring sort.cl.

SIMT kernels (one thread per particle, cell or block) at module scope; the tile kernels, whose
block of keys is a compile-time shape, come from `functools.cache`d factories (one Warp module
each via module="unique").

counting: cell_histogram (cell id, rank = wp.atomic_add's old count), the multi-level tile scan of
the counts (scan_warp.py's block scan, ported), counting_scatter, then sort_cells: one thread per
cell sorts its segment by particle index, an insertion sort up to SMALL_CELL particles and a heap
sort beyond. Warp has no work-group barrier in SIMT code, so sort.cl's cooperative bitonic sort of
the long cells has no twin here: on CUDA a crowded cell is one thread's O(k log k) work.

radix: cell_keys, then per pass radix_histogram (a tile of keys -> tile_atomic_add_indexed of ones
at digit * blocks + block; keys past n go to index -1, which Warp skips), the tile scan of the
histogram, radix_bases (per block: the scanned offset of each digit minus the block's own count of
smaller digits) and radix_scatter: the block sorted by the unique key digit * block + position
(tile_sort: unique keys make its unstable order the stable one), the keys gathered back by
position (tile_load_indexed), each written to bases[digit] + its sorted position
(tile_store_indexed; -1 for keys past n). cell_bounds marks each non-empty cell's first and
one-past-last position in the sorted keys; their differences (cell_counts), scanned, are cell_start.
Where a block is one thread (Warp's CPU device), radix_histogram_serial / radix_scatter_serial do
the same per-block work as plain loops over the block's keys in order.
"""

# no `from __future__ import annotations`: Warp reads the kernels' dtypes from live annotations

import functools

import warp as wp

SMALL_CELL = 32  # as gpgpu/workloads/sort/geometry.py


@wp.func
def axis_cell(p: float, origin: float, inv_cell: float, grid: int) -> int:
    # (p - origin) * inv_cell: a subtraction and a multiplication, each correctly rounded
    v = wp.floor((p - origin) * inv_cell)
    return int(wp.min(wp.max(v, 0.0), float(grid - 1)))


@wp.func
def cell_of(p: wp.vec4, origin: float, inv_cell: float, grid: int) -> int:
    gx = axis_cell(p[0], origin, inv_cell, grid)
    gy = axis_cell(p[1], origin, inv_cell, grid)
    gz = axis_cell(p[2], origin, inv_cell, grid)
    return (gz * grid + gy) * grid + gx


# ---- counting sort ------------------------------------------------------------------------------
@wp.kernel(enable_backward=False)
def cell_histogram(pos: wp.array[wp.vec4], cells: wp.array[wp.uint32], rank: wp.array[wp.uint32],
                   count: wp.array[wp.uint32], origin: float, inv_cell: float, grid: int):
    i = wp.tid()
    c = cell_of(pos[i], origin, inv_cell, grid)
    cells[i] = wp.uint32(c)
    rank[i] = wp.atomic_add(count, c, wp.uint32(1))  # the old count: this particle's slot in its cell


@wp.kernel(enable_backward=False)
def counting_scatter(cells: wp.array[wp.uint32], rank: wp.array[wp.uint32], cell_start: wp.array[wp.uint32],
                     order: wp.array[wp.uint32]):
    i = wp.tid()
    order[int(cell_start[int(cells[i])] + rank[i])] = wp.uint32(i)


@wp.func
def sift_down(order: wp.array[wp.uint32], s: int, root: int, end: int):
    r = root
    while 2 * r + 1 < end:
        child = 2 * r + 1
        if child + 1 < end:
            if order[s + child] < order[s + child + 1]:
                child = child + 1
        top = order[s + r]
        below = order[s + child]
        if top >= below:
            break
        order[s + r] = below
        order[s + child] = top
        r = child


@wp.kernel(enable_backward=False)
def sort_cells(cell_start: wp.array[wp.uint32], order: wp.array[wp.uint32]):
    """A cell's segment in atomic order -> ascending particle index (the stable order)."""
    c = wp.tid()
    s = int(cell_start[c])
    k = int(cell_start[c + 1]) - s
    if k <= SMALL_CELL:
        for j in range(1, k):  # insertion sort
            v = order[s + j]
            m = j
            while m > 0:
                u = order[s + m - 1]
                if u <= v:
                    break
                order[s + m] = u
                m = m - 1
            order[s + m] = v
    else:
        for r in range(k // 2 - 1, -1, -1):  # heap sort: build the max-heap, then take its tops
            sift_down(order, s, r, k)
        for end in range(k - 1, 0, -1):
            top = order[s]
            order[s] = order[s + end]
            order[s + end] = top
            sift_down(order, s, 0, end)


# ---- radix sort ---------------------------------------------------------------------------------
@wp.kernel(enable_backward=False)
def cell_keys(pos: wp.array[wp.vec4], keys: wp.array[wp.uint32], values: wp.array[wp.uint32], origin: float,
              inv_cell: float, grid: int):
    i = wp.tid()
    keys[i] = wp.uint32(cell_of(pos[i], origin, inv_cell, grid))
    values[i] = wp.uint32(i)


@wp.func
def digit_of(key: wp.uint32, position: int, base: int, n: int, shift: int, mask: int) -> int:
    """A key's digit in this pass; -1 past n."""
    if base + position < n:
        return int((key >> wp.uint32(shift)) & wp.uint32(mask))
    return -1


@wp.func
def hist_slot(digit: int, blocks: int, b: int) -> int:
    """Where a digit of block b counts: digit * blocks + b (digit-major); -1 (skipped) past n."""
    if digit < 0:
        return -1
    return digit * blocks + b


@wp.func
def sort_key(key: wp.uint32, position: int, base: int, n: int, shift: int, mask: int, block: int) -> int:
    """digit * block + position: unique, so any sort of it is the stable sort by digit; keys past n
    sort last (digit mask + 1)."""
    digit = mask + 1
    if base + position < n:
        digit = int((key >> wp.uint32(shift)) & wp.uint32(mask))
    return digit * block + position


@wp.func
def position_of(s: int, block: int) -> int:
    return s % block


@wp.func
def base_index(s: int, block: int, mask: int, blocks: int, b: int) -> int:
    digit = s // block
    if digit > mask:
        return -1
    return digit * blocks + b


@wp.func
def destination(s: int, base: int, position: int, block: int, mask: int) -> int:
    if s // block > mask:
        return -1
    return base + position


@wp.kernel(enable_backward=False)
def radix_bases(hist: wp.array[wp.uint32], offsets: wp.array[wp.uint32], bases: wp.array[wp.int32], blocks: int,
                digits: int):
    """Per block: where its first key of each digit goes, minus that digit's first position in the
    block once sorted (the block's count of smaller digits), so destination = base + position."""
    b = wp.tid()
    run = int(0)
    for d in range(digits):
        i = d * blocks + b
        bases[i] = int(offsets[i]) - run
        run = run + int(hist[i])


@wp.kernel(enable_backward=False)
def cell_bounds(keys: wp.array[wp.uint32], first: wp.array[wp.uint32], last: wp.array[wp.uint32], n: int):
    """The first and one-past-last position of every non-empty cell (as sort.cl): n + 1 threads,
    both arrays cleared to 0 first; their difference, scanned, is cell_start."""
    p = wp.tid()
    before = keys[wp.max(p, 1) - 1]
    here = keys[wp.min(p, n - 1)]
    if p == 0 or p == n or before != here:
        if p > 0:
            last[int(before)] = wp.uint32(p)
        if p < n:
            first[int(here)] = wp.uint32(p)


@wp.kernel(enable_backward=False)
def cell_counts(first: wp.array[wp.uint32], last: wp.array[wp.uint32], counts: wp.array[wp.uint32], cells: int):
    c = wp.tid()
    if c < cells:
        counts[c] = last[c] - first[c]
    else:
        counts[c] = wp.uint32(0)


# One thread per block, its keys in order (Warp's CPU device runs one thread per block anyway):
# the histogram and the stable scatter of the tile kernels below as serial loops, each thread
# owning its block's column of hist / offsets, so no atomics and no sort are needed.
@wp.kernel(enable_backward=False)
def radix_histogram_serial(keys: wp.array[wp.uint32], hist: wp.array[wp.uint32], n: int, shift: int, mask: int,
                           blocks: int, block: int):
    b = wp.tid()
    for i in range(b * block, wp.min(b * block + block, n)):
        j = int((keys[i] >> wp.uint32(shift)) & wp.uint32(mask)) * blocks + b
        hist[j] = hist[j] + wp.uint32(1)  # not `+=`, which Warp makes an atomic


@wp.kernel(enable_backward=False)
def radix_scatter_serial(keys_in: wp.array[wp.uint32], values_in: wp.array[wp.uint32],
                         keys_out: wp.array[wp.uint32], values_out: wp.array[wp.uint32],
                         offsets: wp.array[wp.uint32], n: int, shift: int, mask: int, blocks: int, block: int):
    """offsets (the scanned histogram) serve as the block's running cursors and are used up."""
    b = wp.tid()
    for i in range(b * block, wp.min(b * block + block, n)):
        key = keys_in[i]
        j = int((key >> wp.uint32(shift)) & wp.uint32(mask)) * blocks + b
        dst = int(offsets[j])
        offsets[j] = wp.uint32(dst + 1)
        keys_out[dst] = key
        values_out[dst] = values_in[i]


@functools.cache
def radix_histogram_kernel(block: int):
    @wp.kernel(module="unique", enable_backward=False)
    def radix_histogram(keys: wp.array[wp.uint32], hist: wp.array[wp.uint32], n: int, shift: int, mask: int,
                        blocks: int):
        b, _ = wp.tid()
        t = wp.tile_load(keys, shape=block, offset=b * block)
        digit = wp.tile_map(digit_of, t, wp.tile_arange(block, dtype=int), wp.tile_full(block, b * block, dtype=int),
                            wp.tile_full(block, n, dtype=int), wp.tile_full(block, shift, dtype=int),
                            wp.tile_full(block, mask, dtype=int))
        idx = wp.tile_map(hist_slot, digit, wp.tile_full(block, blocks, dtype=int), wp.tile_full(block, b, dtype=int))
        wp.tile_atomic_add_indexed(hist, idx, wp.tile_ones(block, dtype=wp.uint32))

    return radix_histogram


@functools.cache
def radix_scatter_kernel(block: int):
    @wp.kernel(module="unique", enable_backward=False)
    def radix_scatter(keys_in: wp.array[wp.uint32], values_in: wp.array[wp.uint32], keys_out: wp.array[wp.uint32],
                      values_out: wp.array[wp.uint32], bases: wp.array[wp.int32], n: int, shift: int, mask: int,
                      blocks: int):
        b, _ = wp.tid()
        base = b * block
        t = wp.tile_load(keys_in, shape=block, offset=base)
        v = wp.tile_load(values_in, shape=block, offset=base)
        position = wp.tile_arange(block, dtype=int)
        full_block = wp.tile_full(block, block, dtype=int)
        full_mask = wp.tile_full(block, mask, dtype=int)
        s = wp.tile_map(sort_key, t, position, wp.tile_full(block, base, dtype=int), wp.tile_full(block, n, dtype=int),
                        wp.tile_full(block, shift, dtype=int), full_mask, full_block)
        wp.tile_sort(s, v)
        sorted_keys = wp.tile_load_indexed(keys_in, indices=wp.tile_map(position_of, s, full_block), shape=(block,),
                                           offset=(base,))
        at = wp.tile_map(base_index, s, full_block, full_mask, wp.tile_full(block, blocks, dtype=int),
                         wp.tile_full(block, b, dtype=int))
        first = wp.tile_load_indexed(bases, indices=at, shape=(block,), offset=(0,))
        dest = wp.tile_map(destination, s, first, position, full_block, full_mask)
        wp.tile_store_indexed(keys_out, dest, sorted_keys)
        wp.tile_store_indexed(values_out, dest, v)

    return radix_scatter


# ---- the multi-level exclusive scan (scan_warp.py's tile block scan, for uint32) -----------------
@functools.cache
def block_scan_kernel(block: int):
    @wp.kernel(module="unique", enable_backward=False)
    def scan_blocks(x: wp.array[wp.uint32], out: wp.array[wp.uint32], sums: wp.array[wp.uint32]):
        b, lane = wp.tid()
        t = wp.tile_load(x, shape=block, offset=b * block)
        wp.tile_store(out, wp.tile_scan_exclusive(t), offset=b * block)
        total = wp.tile_sum(t)[0]
        if lane == 0:
            sums[b] = total

    return scan_blocks


@wp.kernel(enable_backward=False)
def add_offsets(out: wp.array[wp.uint32], offsets: wp.array[wp.uint32], n: int, block: int):
    i = wp.tid()
    if i < n:
        out[i] = out[i] + offsets[i // block]
