"""Exclusive prefix sum (scan) in NVIDIA Warp, mirroring scan.cl.

The block size (local_size x items) and the dtype are compile-time constants captured by kernel
factories (`functools.cache`d, one Warp module each via module="unique"); n and the chunk length
are kernel arguments. Warp's block scan is the tile API: wp.tile_load a block (zero past the end),
wp.tile_scan_exclusive it (warp scans plus shared memory on CUDA), wp.tile_store it back (writes
past the end skipped). Warp has no addressable shared memory in SIMT code, so the hand-written
Blelloch tree of scan.cl has no twin here; the tile scan is Warp's "subgroup" variant.

The single-pass look-back needs a global fence and reads that bypass L1, which Warp does not
expose: its walk is a native snippet (wp.func_native) with __threadfence and volatile loads on
CUDA. On the CPU Warp runs the blocks of a launch one after another, so every block before this
one has published its prefix already and the walk reads it at once.
"""

# no `from __future__ import annotations`: Warp reads the closures' dtypes from live annotations

import functools

import warp as wp

DTYPES = {"float32": wp.float32, "uint32": wp.uint32}

# lane 0 of a block: publish the aggregate, walk back to an inclusive prefix, publish that.
# state[0] is the block counter, state[1 + b] block b's flag (1 aggregate, 2 prefix).
LOOK_BACK = """
#if defined(__CUDA_ARCH__)
#define GPGPU_FENCE() __threadfence()
#define GPGPU_PUBLISH(p, v) atomicExch((p), (v))
#define GPGPU_FLAG(p) atomicAdd((p), 0u)
#else
#define GPGPU_FENCE()
#define GPGPU_PUBLISH(p, v) (*(p) = (v))
#define GPGPU_FLAG(p) (*(volatile unsigned int*)(p))
#endif
unsigned int* flags = (unsigned int*)state.data + 1;
volatile auto* aggs = aggregates.data;
volatile auto* prefs = prefixes.data;
auto before = aggregate - aggregate;
if (block == 0) {
    prefs[0] = aggregate;
    GPGPU_FENCE();
    GPGPU_PUBLISH(&flags[0], 2u);
    return before;
}
aggs[block] = aggregate;
GPGPU_FENCE();
GPGPU_PUBLISH(&flags[block], 1u);
int j = block - 1;
for (;;) {
    unsigned int flag = GPGPU_FLAG(&flags[j]);
    if (flag == 0u) continue;
    GPGPU_FENCE();
    if (flag == 2u) { before += prefs[j]; break; }
    before += aggs[j];
    --j;
}
prefs[block] = before + aggregate;
GPGPU_FENCE();
GPGPU_PUBLISH(&flags[block], 2u);
return before;
"""


@wp.func_native(LOOK_BACK)
def look_back_f32(block: int, aggregate: wp.float32, state: wp.array[wp.uint32],
                  aggregates: wp.array[wp.float32], prefixes: wp.array[wp.float32]) -> wp.float32: ...


@wp.func_native(LOOK_BACK)
def look_back_u32(block: int, aggregate: wp.uint32, state: wp.array[wp.uint32],
                  aggregates: wp.array[wp.uint32], prefixes: wp.array[wp.uint32]) -> wp.uint32: ...


LOOK_BACKS = {"float32": look_back_f32, "uint32": look_back_u32}


@functools.cache
def block_scan_kernel(block: int, dtype: str):
    """scan_blocks: each block's exclusive scan, its total to sums[block]."""
    T = DTYPES[dtype]

    @wp.kernel(module="unique", enable_backward=False)
    def scan_blocks(x: wp.array[T], out: wp.array[T], sums: wp.array[T]):
        b, lane = wp.tid()
        t = wp.tile_load(x, shape=block, offset=b * block)
        wp.tile_store(out, wp.tile_scan_exclusive(t), offset=b * block)
        total = wp.tile_sum(t)[0]
        if lane == 0:
            sums[b] = total

    return scan_blocks


@functools.cache
def add_offsets_kernel(block: int, dtype: str):
    T = DTYPES[dtype]

    @wp.kernel(module="unique", enable_backward=False)
    def add_offsets(out: wp.array[T], offsets: wp.array[T], n: int):
        i = wp.tid()
        if i < n:
            out[i] = out[i] + offsets[i // block]

    return add_offsets


@functools.cache
def chunk_kernels(dtype: str):
    """chunked: each thread sums its contiguous chunk (pass 1) / scans it from its offset (pass 3)."""
    T = DTYPES[dtype]

    @wp.kernel(module="unique", enable_backward=False)
    def chunk_sums(x: wp.array[T], sums: wp.array[T], n: int, items: int):
        item = wp.tid()
        base = item * items
        if base < n:
            acc = T(0)
            for k in range(wp.min(items, n - base)):
                acc += x[base + k]
            sums[item] = acc

    @wp.kernel(module="unique", enable_backward=False)
    def scan_chunks(x: wp.array[T], out: wp.array[T], offsets: wp.array[T], n: int, items: int):
        item = wp.tid()
        base = item * items
        if base < n:
            run = offsets[item]
            for k in range(wp.min(items, n - base)):
                v = x[base + k]
                out[base + k] = run
                run += v

    return chunk_sums, scan_chunks


@functools.cache
def lookback_kernel(block: int, dtype: str):
    """scan_lookback: one pass. The block's index comes from an atomic counter taken by lane 0
    and shared with the block through a tile reduction (a broadcast: the other lanes add 0)."""
    T = DTYPES[dtype]
    look_back = LOOK_BACKS[dtype]

    @wp.kernel(module="unique", enable_backward=False)
    def scan_lookback(x: wp.array[T], out: wp.array[T], state: wp.array[wp.uint32], aggregates: wp.array[T],
                      prefixes: wp.array[T]):
        _, lane = wp.tid()
        mine = wp.uint32(0)
        if lane == 0:
            mine = wp.atomic_add(state, 0, wp.uint32(1))
        b = int(wp.tile_sum(wp.tile(mine))[0])
        t = wp.tile_load(x, shape=block, offset=b * block)
        scanned = wp.tile_scan_exclusive(t)
        aggregate = wp.tile_sum(t)[0]  # the block's own scan first: its successors wait on it
        before = T(0)
        if lane == 0:
            before = look_back(b, aggregate, state, aggregates, prefixes)
        exclusive = wp.tile_sum(wp.tile(before))[0]
        wp.tile_store(out, wp.tile_map(wp.add, scanned, wp.tile_full(block, exclusive, dtype=T)), offset=b * block)

    return scan_lookback
