"""Memory spaces compared in NVIDIA Warp, mirroring memspace.cl (the read patterns and their
exact sums: gpgpu/workloads/memspace).

Everything swept is a kernel argument except what must be compile-time: the tile's size (a tile
shape), the table's length (a by-value vector type) and the private array's length (a local
vector type, one module per array_size from `private_kernel`).

- local-banks: Warp has no shared array a SIMT thread indexes; a tiled launch stages the table in
  a shared-memory tile (wp.tile_load(storage="shared")) and each thread reads it at its own index
  with wp.tile_extract. Threads walk "virtual lanes" range(lane, local_size, wp.block_dim()): one
  pass on CUDA, every work-item of the group in turn on the CPU (effective block_dim 1).
- table=constant: Warp has no __constant address space; the table is a by-value vector kernel
  parameter (CUDA keeps launch parameters in a constant bank), as blur's weights=constant.
- image-2d: a Texture2D, point-sampled at texel centres (CLOSEST, unnormalised coordinates).
"""

from __future__ import annotations

import functools

import warp as wp

TILE = 1024  # geometry.TILE
TABLE_SIZE = 256  # geometry.TABLE_SIZE
TableVector = wp.types.vector(length=TABLE_SIZE, dtype=wp.float32)


@wp.func
def first_position(gid: int, items: int, contiguous: int) -> int:
    if contiguous != 0:
        return gid * items
    return gid


@wp.func
def position_step(grid: int, contiguous: int) -> int:
    if contiguous != 0:
        return 1
    return grid


@wp.kernel(enable_backward=False)
def read_coalesced(x: wp.array[wp.float32], sums: wp.array[wp.float32], n: int, items: int, grid: int,
                   contiguous: int):
    """Position p reads element p; four accumulators (read k into k mod 4)."""
    gid = wp.tid()
    p = first_position(gid, items, contiguous)
    step = position_step(grid, contiguous)
    acc0 = wp.float32(0.0)
    acc1 = wp.float32(0.0)
    acc2 = wp.float32(0.0)
    acc3 = wp.float32(0.0)
    full = items - items % 4
    for _k in range(0, full, 4):
        if p + 3 * step < n:
            acc0 += x[p]
            acc1 += x[p + step]
            acc2 += x[p + 2 * step]
            acc3 += x[p + 3 * step]
        else:
            if p < n:
                acc0 += x[p]
            if p + step < n:
                acc1 += x[p + step]
            if p + 2 * step < n:
                acc2 += x[p + 2 * step]
        p += 4 * step
    for _k in range(full, items):
        if p < n:
            acc0 += x[p]
        p += step
    sums[gid] = (acc0 + acc1) + (acc2 + acc3)


@wp.kernel(enable_backward=False)
def read_coalesced_vec4(xv: wp.array[wp.vec4], x: wp.array[wp.float32], sums: wp.array[wp.float32], n: int,
                        items: int, grid: int, contiguous: int):
    """read_coalesced over whole vec4s (position p: elements 4p .. 4p + 3); work-item 0 adds the
    last n % 4 floats from the float view of the same buffer."""
    gid = wp.tid()
    positions = n // 4
    p = first_position(gid, items, contiguous)
    step = position_step(grid, contiguous)
    acc0 = wp.vec4(0.0)
    acc1 = wp.vec4(0.0)
    acc2 = wp.vec4(0.0)
    acc3 = wp.vec4(0.0)
    full = items - items % 4
    for _k in range(0, full, 4):
        if p + 3 * step < positions:
            acc0 += xv[p]
            acc1 += xv[p + step]
            acc2 += xv[p + 2 * step]
            acc3 += xv[p + 3 * step]
        else:
            if p < positions:
                acc0 += xv[p]
            if p + step < positions:
                acc1 += xv[p + step]
            if p + 2 * step < positions:
                acc2 += xv[p + 2 * step]
        p += 4 * step
    for _k in range(full, items):
        if p < positions:
            acc0 += xv[p]
        p += step
    v = (acc0 + acc1) + (acc2 + acc3)
    total = (v[0] + v[1]) + (v[2] + v[3])
    if gid == 0:
        for e in range(positions * 4, n):
            total += x[e]
    sums[gid] = total


@wp.kernel(enable_backward=False)
def read_strided(x: wp.array[wp.float32], sums: wp.array[wp.float32], n: int, rows: int, stride: int, items: int,
                 grid: int, contiguous: int):
    """Position p = q rows + r reads element r stride + q; (q, r) advance with one carry."""
    gid = wp.tid()
    p = first_position(gid, items, contiguous)
    step = position_step(grid, contiguous)
    q = p // rows
    r = p % rows
    dq = step // rows
    dr = step % rows
    acc = wp.float32(0.0)
    for _k in range(items):
        e = r * stride + q
        if q < stride and e < n:
            acc += x[e]
        r += dr
        q += dq
        if r >= rows:
            r -= rows
            q += 1
    sums[gid] = acc


@wp.kernel(enable_backward=False)
def read_random(x: wp.array[wp.float32], perm: wp.array[wp.uint32], sums: wp.array[wp.float32], n: int, items: int,
                grid: int, contiguous: int):
    """Position p reads element perm[p]."""
    gid = wp.tid()
    p = first_position(gid, items, contiguous)
    step = position_step(grid, contiguous)
    acc = wp.float32(0.0)
    for _k in range(items):
        if p < n:
            acc += x[int(perm[p])]
        p += step
    sums[gid] = acc


@wp.func
def read_count(gid: int, items: int, n: int) -> int:
    return wp.clamp(n - gid * items, 0, items)


@wp.kernel(enable_backward=False)
def read_local_banks(table: wp.array[wp.float32], sums: wp.array[wp.float32], n: int, items: int,
                     local_size: int, bank_stride: int):
    """The group's tile in shared memory, read at (lid * bank_stride + k) mod TILE."""
    group, lane = wp.tid()
    tile = wp.tile_load(table, shape=TILE, storage="shared")
    for lid in range(lane, local_size, wp.block_dim()):
        gid = group * local_size + lid
        bank = lid * bank_stride
        acc = wp.float32(0.0)
        for k in range(read_count(gid, items, n)):
            acc += wp.tile_extract(tile, (bank + k) & (TILE - 1))
        sums[gid] = acc


@wp.kernel(enable_backward=False)
def read_table_global(table: wp.array[wp.float32], sums: wp.array[wp.float32], n: int, items: int,
                      divergent: int):
    """Read k of work-item gid: table[k] (broadcast) or table[(gid + k) mod TABLE_SIZE]."""
    gid = wp.tid()
    start = gid * divergent
    acc = wp.float32(0.0)
    for k in range(read_count(gid, items, n)):
        acc += table[(start + k) & (TABLE_SIZE - 1)]
    sums[gid] = acc


@wp.kernel(enable_backward=False)
def read_table_parameter(table: TableVector, sums: wp.array[wp.float32], n: int, items: int, divergent: int):
    """read_table_global with the table a by-value kernel parameter (Warp's nearest to __constant)."""
    gid = wp.tid()
    start = gid * divergent
    acc = wp.float32(0.0)
    for k in range(read_count(gid, items, n)):
        acc += table[(start + k) & (TABLE_SIZE - 1)]
    sums[gid] = acc


@functools.cache
def private_kernel(array_size: int):
    """read_private: arr[j] = table[(gid + j) mod TABLE_SIZE] for j < array_size in a local
    vector, read at (gid + k) mod array_size (an index no unrolling makes constant)."""
    Array = wp.types.vector(length=array_size, dtype=wp.float32)

    @wp.kernel(module="unique", enable_backward=False)
    def read_private(table: wp.array[wp.float32], sums: wp.array[wp.float32], n: int, items: int):
        gid = wp.tid()
        arr = Array()
        for j in range(array_size):
            arr[j] = table[(gid + j) & (TABLE_SIZE - 1)]
        i = gid % array_size
        acc = wp.float32(0.0)
        for _k in range(read_count(gid, items, n)):
            acc += arr[i]
            i += 1
            if i == array_size:
                i = 0
        sums[gid] = acc

    return read_private


@wp.kernel(enable_backward=False)
def read_buffer_2d(image: wp.array2d[wp.float32], sums: wp.array[wp.float32], width: int, rows: int, items: int):
    """`items` texels down one column (dim = (row blocks, width))."""
    block, column = wp.tid()
    acc = wp.float32(0.0)
    for k in range(items):
        row = block * items + k
        if row < rows:
            acc += image[row, column]
    sums[block * width + column] = acc


@wp.kernel(enable_backward=False)
def read_image_2d(image: wp.Texture2D, sums: wp.array[wp.float32], width: int, rows: int, items: int):
    """read_buffer_2d through a Texture2D, point-sampled at texel centres."""
    block, column = wp.tid()
    acc = wp.float32(0.0)
    u = wp.float32(column) + 0.5
    for k in range(items):
        row = block * items + k
        if row < rows:
            acc += wp.texture_sample(image, wp.vec2f(u, wp.float32(row) + 0.5), dtype=float)
    sums[block * width + column] = acc
