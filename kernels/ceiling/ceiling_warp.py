"""Device ceilings in NVIDIA Warp, mirroring ceiling.cl.

read and copy take their launch shape as arguments (items_per_thread as wp.vec4s per work-item,
the work-items covering the set once as the grid stride (a launch of several times that many
reads the set once per replica), contiguous != 0 for one chunk per work-item, passes over the
working set, each pass handing every chunk to the next work-item as in ceiling.cl), so they are
plain module-scope kernels. fma's chain count, lane count, step count and constants must be
compile-time (the chains live in registers): a factory builds one kernel per constant set, in
its own module.
"""

from __future__ import annotations

import functools

import warp as wp


@wp.kernel(enable_backward=False)
def ceiling_read(x: wp.array[wp.vec4], partial: wp.array[wp.float32], n4: int, stride: int,
                 items: int, contiguous: int, passes: int):
    """Read-only stream: four vec4 accumulators per work-item, one partial sum per work-item."""
    gid = wp.tid()
    acc0 = wp.vec4(0.0)
    acc1 = wp.vec4(0.0)
    acc2 = wp.vec4(0.0)
    acc3 = wp.vec4(0.0)
    full = items - items % 4
    for p in range(passes):
        owner = (gid % stride + p) % stride
        base = owner  # ELEMENT(owner, k, stride) of ceiling.cl, written as base + k * step
        step = stride
        if contiguous != 0:
            base = owner * items
            step = 1
        for k in range(0, full, 4):
            i = base + k * step
            if i + 3 * step < n4:
                acc0 += x[i]
                acc1 += x[i + step]
                acc2 += x[i + 2 * step]
                acc3 += x[i + 3 * step]
            else:
                if i < n4:
                    acc0 += x[i]
                if i + step < n4:
                    acc1 += x[i + step]
                if i + 2 * step < n4:
                    acc2 += x[i + 2 * step]
        for k in range(full, items):
            i = base + k * step
            if i < n4:
                acc0 += x[i]
    s = (acc0 + acc1) + (acc2 + acc3)
    partial[gid] = (s[0] + s[1]) + (s[2] + s[3])


@wp.kernel(enable_backward=False)
def ceiling_copy(x: wp.array[wp.vec4], y: wp.array[wp.vec4], n4: int, stride: int, items: int,
                 contiguous: int, passes: int):
    """Read + write stream of vec4s."""
    gid = wp.tid()
    for p in range(passes):
        owner = (gid % stride + p) % stride
        base = owner
        step = stride
        if contiguous != 0:
            base = owner * items
            step = 1
        for k in range(items):
            i = base + k * step
            if i < n4:
                y[i] = x[i]


@functools.cache
def fma_kernel(iterations: int, chains: int, lanes: int, m: float, c: float):
    """ceiling_fma: `chains` x `lanes` independent chains a <- a * m + c of `iterations` steps
    each, chain j lane l started at x[gid] + 0.125 j + 0.0625 l; out[gid] is their sum. The
    chains are one register vector, so the step is chains x lanes independent multiply-adds
    (contracted to FMA by the CUDA compiler, as ceiling.cl's a * m + c is)."""
    width = chains * lanes
    chain_vec = wp.types.vector(length=width, dtype=wp.float32)

    @wp.kernel(module="unique", enable_backward=False)
    def ceiling_fma(x: wp.array[wp.float32], out: wp.array[wp.float32], n: int):
        gid = wp.tid()
        if gid >= n:
            return
        a = chain_vec()
        for j in range(wp.static(width)):
            a[j] = x[gid] + 0.125 * float(j // wp.static(lanes)) + 0.0625 * float(j % wp.static(lanes))
        add = chain_vec(wp.float32(c))
        for _ in range(iterations):
            a = a * wp.float32(m) + add
        total = float(0.0)
        for j in range(wp.static(width)):
            total += a[j]
        out[gid] = total

    return ceiling_fma
