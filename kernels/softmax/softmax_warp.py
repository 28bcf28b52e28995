"""Row-wise softmax in NVIDIA Warp, mirroring softmax.cl.

The variant (three-pass or online) is a compile-time constant captured by a kernel factory
(`functools.cache`d, one Warp module each via module="unique"); rows and cols are kernel arguments.

A work-group per row is a tile kernel (wp.launch_tiled, dim=[rows], block_dim=local_size): each
thread strides over the row by wp.block_dim() and the block combines its threads' values with tile
reductions (warp shuffles plus shared memory on CUDA), since SIMT code has no addressable shared
memory. The online pairs (m, d) merge by the same rule as softmax.cl's tree, applied to the whole
block at once: M = tile_max(m), then tile_sum(d exp(m - M)). On the CPU Warp runs a block on one
thread (block_dim 1), so there that thread walks the whole row.
A work-item per row is a plain SIMT kernel (wp.tid() the row).

wp.exp is Warp's full-precision exp (fast_math stays off: CUDA's expf is 2 ulp).
"""

# no `from __future__ import annotations`: Warp reads the kernels' argument types from live annotations

import functools

import warp as wp

LOWEST = -3.4028234663852886e38  # the lowest finite float32: an empty share merges as (LOWEST, 0), never NaN


@wp.func
def online_step(m: wp.float32, d: wp.float32, v: wp.float32) -> wp.vec2:
    """One element into the running pair: d exp(m - m') + exp(v - m'), m' = max(m, v); one of the
    two exps is exp(0) = 1, so only exp(lo - hi) is evaluated. Returns (m', d')."""
    hi = wp.max(m, v)
    e = wp.exp(wp.min(m, v) - hi)
    return wp.vec2(hi, wp.where(v > m, d * e + 1.0, d + e))


@functools.cache
def group_kernel(online: bool):
    """softmax over a row per block; the threads' shares merged by tile reductions."""

    @wp.kernel(module="unique", enable_backward=False)
    def softmax_group(x: wp.array2d[wp.float32], y: wp.array2d[wp.float32], cols: int):
        row, lane = wp.tid()
        step = wp.block_dim()
        m = wp.float32(LOWEST)
        if wp.static(online):
            d = wp.float32(0.0)
            for j in range(lane, cols, step):
                pair = online_step(m, d, x[row, j])
                m = pair[0]
                d = pair[1]
            row_max = wp.tile_max(wp.tile(m))[0]
            total = wp.tile_sum(wp.tile(d * wp.exp(m - row_max)))[0]
        else:
            for j in range(lane, cols, step):
                m = wp.max(m, x[row, j])
            row_max = wp.tile_max(wp.tile(m))[0]
            s = wp.float32(0.0)
            for j in range(lane, cols, step):
                s += wp.exp(x[row, j] - row_max)
            total = wp.tile_sum(wp.tile(s))[0]
        inv = 1.0 / total
        for j in range(lane, cols, step):
            y[row, j] = wp.exp(x[row, j] - row_max) * inv

    return softmax_group


@functools.cache
def item_kernel(online: bool):
    """softmax over a row per thread, no cooperation."""

    @wp.kernel(module="unique", enable_backward=False)
    def softmax_item(x: wp.array2d[wp.float32], y: wp.array2d[wp.float32], rows: int, cols: int):
        row = wp.tid()
        if row >= rows:
            return
        row_max = wp.float32(LOWEST)
        if wp.static(online):
            d = wp.float32(0.0)
            for j in range(cols):
                pair = online_step(row_max, d, x[row, j])
                row_max = pair[0]
                d = pair[1]
            total = d
        else:
            for j in range(cols):
                row_max = wp.max(row_max, x[row, j])
            total = wp.float32(0.0)
            for j in range(cols):
                total += wp.exp(x[row, j] - row_max)
        inv = 1.0 / total
        for j in range(cols):
            y[row, j] = wp.exp(x[row, j] - row_max) * inv

    return softmax_item
