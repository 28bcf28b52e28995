"""Reductions (sum / min / max / dot) of float32 vectors in NVIDIA Warp, mirroring reduce.cl.

What OpenCL gets as -D macros arrives here two ways: the operation (and, for the tree, the tile
width) is a compile-time constant captured by a kernel factory (`functools.cache`d, one Warp
module per constant set via module="unique", so each compiles once and is cached on disk);
everything else swept (n, local_size, items_per_thread, access, finish) is a kernel argument.

Warp has no user-visible local memory or barriers in SIMT code, so the work-group combine is a
tile reduction (wp.tile_sum / tile_min / tile_max over wp.tile() of per-thread values), which
Warp lowers to warp shuffles plus one shared-memory slot per warp on CUDA. Tile kernels are
launched with wp.launch_tiled(dim=[groups], block_dim=local_size); their per-thread loops walk
"virtual lanes" range(lane, local_size, wp.block_dim()): one pass on CUDA (block_dim ==
local_size), all local_size work-items of the group in turn on the CPU (effective block_dim 1,
the work-item loop PoCL runs too), so every device does the geometry of geometry.plan().
"""

from __future__ import annotations

import functools
import math

import warp as wp

OPS = ("sum", "min", "max", "dot")
ACCUMULATORS = 4  # independent accumulators of the coarsened loop (geometry.ACCUMULATORS)


@wp.func
def load_x(x: wp.array[wp.float32], y: wp.array[wp.float32], i: int) -> wp.float32:
    return x[i]


@wp.func
def load_xy(x: wp.array[wp.float32], y: wp.array[wp.float32], i: int) -> wp.float32:
    return x[i] * y[i]


@wp.func
def load4_x(x: wp.array[wp.vec4], y: wp.array[wp.vec4], i: int) -> wp.vec4:
    return x[i]


@wp.func
def load4_xy(x: wp.array[wp.vec4], y: wp.array[wp.vec4], i: int) -> wp.vec4:
    return wp.cw_mul(x[i], y[i])


@wp.func
def group_result(out: wp.array[wp.float32], group: int, lane: int, total: wp.float32,
                 finish_atomic: int, op_code: int):
    """write_group_result of reduce.cl: lane 0 stores the group's value in out[group], or
    combines it into out[0] atomically (op_code 0 sum, 1 min, 2 max)."""
    if lane == 0:
        if finish_atomic == 0:
            out[group] = total
        elif op_code == 0:
            wp.atomic_add(out, 0, total)
        elif op_code == 1:
            wp.atomic_min(out, 0, total)
        else:
            wp.atomic_max(out, 0, total)


class _Op:
    """Compile-time facts about one operation, captured by the kernel factories."""

    def __init__(self, op: str):
        if op not in OPS:
            raise ValueError(f"unknown reduce op {op!r}; valid: {', '.join(OPS)}")
        self.combine = {"sum": wp.add, "dot": wp.add, "min": wp.min, "max": wp.max}[op]
        self.identity = {"sum": 0.0, "dot": 0.0, "min": math.inf, "max": -math.inf}[op]
        self.code = {"sum": 0, "dot": 0, "min": 1, "max": 2}[op]
        self.dot = op == "dot"
        self.load = load_xy if self.dot else load_x
        self.load4 = load4_xy if self.dot else load4_x


@functools.cache
def atomic_kernel(op: str):
    """reduce_atomic: every element combined into out[0] by one atomic (scatter)."""
    o = _Op(op)
    load, code = o.load, o.code

    @wp.kernel(module="unique", enable_backward=False)
    def reduce_atomic(x: wp.array[wp.float32], y: wp.array[wp.float32],
                      out: wp.array[wp.float32], n: int):
        i = wp.tid()
        if i < n:
            value = load(x, y, i)
            if wp.static(code == 0):
                wp.atomic_add(out, 0, value)
            elif wp.static(code == 1):
                wp.atomic_min(out, 0, value)
            else:
                wp.atomic_max(out, 0, value)

    return reduce_atomic


@functools.cache
def tree_kernel(op: str, local_size: int, extra_words: int = 0):
    """reduce_tree: each group stages 2 x local_size elements in two shared-memory tiles,
    combines them pairwise (the first add during load), and reduces the tile.

    tile_load zero-fills past the end, which is the identity of a sum but not of min/max:
    there the tiles are shifted back to end at n, re-reading elements another tile already
    covered (harmless: min/max are idempotent). Needs n >= local_size (checked by the caller).

    extra_words > 0 (the local_extra axis): a shared tile of that many floats the reduction does
    not need. Warp sizes a tile kernel's shared memory in codegen, from every shared tile it
    declares, used or not (Adjoint.get_total_required_shared), and requests that much dynamic
    shared memory at each CUDA launch; so the uninitialised tile_empty reserves its bytes without
    a touch the compiler could not remove, and costs no stores."""
    o = _Op(op)
    combine, ls, dot, clamp = o.combine, local_size, o.dot, o.code != 0
    words, padded = max(extra_words, 1), extra_words > 0

    @wp.kernel(module="unique", enable_backward=False)
    def reduce_tree(x: wp.array[wp.float32], y: wp.array[wp.float32],
                    partials: wp.array[wp.float32], n: int):
        group, lane = wp.tid()
        if wp.static(padded):
            pad = wp.tile_empty(shape=words, dtype=wp.float32, storage="shared")  # noqa: F841 - reserved only
        first = group * (2 * ls)
        second = first + ls
        if wp.static(clamp):
            first = wp.min(first, n - ls)
            second = wp.min(second, n - ls)
        if wp.static(dot):
            a = wp.tile_map(wp.mul, wp.tile_load(x, shape=ls, offset=first, storage="shared"),
                            wp.tile_load(y, shape=ls, offset=first, storage="shared"))
            b = wp.tile_map(wp.mul, wp.tile_load(x, shape=ls, offset=second, storage="shared"),
                            wp.tile_load(y, shape=ls, offset=second, storage="shared"))
        else:
            a = wp.tile_load(x, shape=ls, offset=first, storage="shared")
            b = wp.tile_load(x, shape=ls, offset=second, storage="shared")
        pairs = wp.tile_map(combine, a, b)
        if wp.static(o.code == 0):
            reduced = wp.tile_sum(pairs)
        elif wp.static(o.code == 1):
            reduced = wp.tile_min(pairs)
        else:
            reduced = wp.tile_max(pairs)
        total = reduced[0]
        if lane == 0:
            partials[group] = total

    return reduce_tree


@functools.cache
def partials_kernel(op: str):
    """reduce_partials: one group folds the m partials of pass 1 (dot is a plain sum here)."""
    o = _Op("sum" if op == "dot" else op)
    combine, identity, code = o.combine, o.identity, o.code

    @wp.kernel(module="unique", enable_backward=False)
    def reduce_partials(partials: wp.array[wp.float32], out: wp.array[wp.float32], m: int,
                        local_size: int):
        _group, lane = wp.tid()
        value = wp.float32(identity)
        for v in range(lane, local_size, wp.block_dim()):
            for i in range(v, m, local_size):
                value = combine(value, partials[i])
        tile = wp.tile(value)
        if wp.static(code == 0):
            reduced = wp.tile_sum(tile)
        elif wp.static(code == 1):
            reduced = wp.tile_min(tile)
        else:
            reduced = wp.tile_max(tile)
        total = reduced[0]
        if lane == 0:
            out[0] = total

    return reduce_partials


@functools.cache
def coarse_kernel(op: str):
    """reduce_coarse: each work-item folds items_per_thread elements, element k into
    accumulator k % 4 (so adds overlap), then the group combines the work-items' values.
    `stride` is the global size; contiguous != 0 gives each work-item its own chunk."""
    o = _Op(op)
    combine, identity, load, code = o.combine, o.identity, o.load, o.code

    @wp.kernel(module="unique", enable_backward=False)
    def reduce_coarse(x: wp.array[wp.float32], y: wp.array[wp.float32], out: wp.array[wp.float32],
                      n: int, local_size: int, stride: int, items: int, contiguous: int,
                      finish_atomic: int):
        group, lane = wp.tid()
        value = wp.float32(identity)
        full = items - items % 4
        for v in range(lane, local_size, wp.block_dim()):
            gid = group * local_size + v
            base = gid  # ELEMENT(gid, k, stride) of reduce.cl, written as base + k * step
            step = stride
            if contiguous != 0:
                base = gid * items
                step = 1
            a0 = wp.float32(identity)
            a1 = wp.float32(identity)
            a2 = wp.float32(identity)
            a3 = wp.float32(identity)
            for k in range(0, full, 4):
                i = base + k * step
                if i < n:
                    a0 = combine(a0, load(x, y, i))
                if i + step < n:
                    a1 = combine(a1, load(x, y, i + step))
                if i + 2 * step < n:
                    a2 = combine(a2, load(x, y, i + 2 * step))
                if i + 3 * step < n:
                    a3 = combine(a3, load(x, y, i + 3 * step))
            for k in range(full, items):  # items % 4 left over: accumulators 0, 1, 2
                i = base + k * step
                if i < n:
                    if k == full:
                        a0 = combine(a0, load(x, y, i))
                    elif k == full + 1:
                        a1 = combine(a1, load(x, y, i))
                    else:
                        a2 = combine(a2, load(x, y, i))
            value = combine(value, combine(combine(combine(a0, a1), a2), a3))
        tile = wp.tile(value)
        if wp.static(code == 0):
            reduced = wp.tile_sum(tile)
        elif wp.static(code == 1):
            reduced = wp.tile_min(tile)
        else:
            reduced = wp.tile_max(tile)
        total = reduced[0]
        group_result(out, group, lane, total, finish_atomic, code)

    return reduce_coarse


@functools.cache
def vec4_kernel(op: str):
    """reduce_vec4: the coarsened loop over wp.vec4 loads (n4 = n / 4 vectors); the four lanes
    of the vector are the four accumulators."""
    o = _Op(op)
    combine, identity, load4, code = o.combine, o.identity, o.load4, o.code

    load = o.load

    @wp.kernel(module="unique", enable_backward=False)
    def reduce_vec4(x: wp.array[wp.vec4], y: wp.array[wp.vec4], out: wp.array[wp.float32],
                    n4: int, local_size: int, stride: int, items: int, contiguous: int,
                    xs: wp.array[wp.float32], ys: wp.array[wp.float32], n: int):
        group, lane = wp.tid()
        value = wp.float32(identity)
        if group == 0 and lane == 0:  # the elements past the last whole vec4
            for i in range(4 * n4, n):
                value = combine(value, load(xs, ys, i))
        for v in range(lane, local_size, wp.block_dim()):
            gid = group * local_size + v
            base = gid
            step = stride
            if contiguous != 0:
                base = gid * items
                step = 1
            acc = wp.vec4(wp.float32(identity))
            for k in range(items):
                i = base + k * step
                if i < n4:
                    acc = combine(acc, load4(x, y, i))
            value = combine(value, combine(combine(acc[0], acc[1]), combine(acc[2], acc[3])))
        tile = wp.tile(value)
        if wp.static(code == 0):
            reduced = wp.tile_sum(tile)
        elif wp.static(code == 1):
            reduced = wp.tile_min(tile)
        else:
            reduced = wp.tile_max(tile)
        total = reduced[0]
        if lane == 0:
            out[group] = total

    return reduce_vec4


@functools.cache
def subgroup_kernel(op: str):
    """reduce_subgroup: a grid-stride loop with one accumulator, then the group combine, which
    in Warp is the same tile reduction (shuffles within each warp on CUDA)."""
    o = _Op(op)
    combine, identity, load, code = o.combine, o.identity, o.load, o.code

    @wp.kernel(module="unique", enable_backward=False)
    def reduce_subgroup(x: wp.array[wp.float32], y: wp.array[wp.float32],
                        out: wp.array[wp.float32], n: int, local_size: int, stride: int,
                        items: int):
        group, lane = wp.tid()
        value = wp.float32(identity)
        for v in range(lane, local_size, wp.block_dim()):
            gid = group * local_size + v
            acc = wp.float32(identity)
            for k in range(items):
                i = gid + k * stride
                if i < n:
                    acc = combine(acc, load(x, y, i))
            value = combine(value, acc)
        tile = wp.tile(value)
        if wp.static(code == 0):
            reduced = wp.tile_sum(tile)
        elif wp.static(code == 1):
            reduced = wp.tile_min(tile)
        else:
            reduced = wp.tile_max(tile)
        total = reduced[0]
        if lane == 0:
            out[group] = total

    return reduce_subgroup


@functools.cache
def private_kernel(op: str):
    """reduce_private: wp.vec4 loads into four vec4 accumulators (vector k into accumulator
    k % 4), no group combine at all; every work-item writes its own partial."""
    o = _Op(op)
    combine, identity, load4 = o.combine, o.identity, o.load4

    load = o.load

    @wp.kernel(module="unique", enable_backward=False)
    def reduce_private(x: wp.array[wp.vec4], y: wp.array[wp.vec4], partials: wp.array[wp.float32],
                       n4: int, stride: int, items: int, contiguous: int,
                       xs: wp.array[wp.float32], ys: wp.array[wp.float32], n: int):
        gid = wp.tid()
        base = gid
        step = stride
        if contiguous != 0:
            base = gid * items
            step = 1
        acc0 = wp.vec4(wp.float32(identity))
        acc1 = acc0
        acc2 = acc0
        acc3 = acc0
        full = items - items % 4
        for k in range(0, full, 4):
            i = base + k * step
            if i + 3 * step < n4:
                acc0 = combine(acc0, load4(x, y, i))
                acc1 = combine(acc1, load4(x, y, i + step))
                acc2 = combine(acc2, load4(x, y, i + 2 * step))
                acc3 = combine(acc3, load4(x, y, i + 3 * step))
            else:
                if i < n4:
                    acc0 = combine(acc0, load4(x, y, i))
                if i + step < n4:
                    acc1 = combine(acc1, load4(x, y, i + step))
                if i + 2 * step < n4:
                    acc2 = combine(acc2, load4(x, y, i + 2 * step))
        for k in range(full, items):
            i = base + k * step
            if i < n4:
                acc0 = combine(acc0, load4(x, y, i))
        acc = combine(combine(acc0, acc1), combine(acc2, acc3))
        value = combine(combine(acc[0], acc[1]), combine(acc[2], acc[3]))
        if gid == 0:  # the elements past the last whole vec4
            for i in range(4 * n4, n):
                value = combine(value, load(xs, ys, i))
        partials[gid] = value

    return reduce_private


@wp.func
def two_sum(a: wp.float32, b: wp.float32) -> wp.vec2:
    """Knuth's error-free TwoSum: (s, e) with s + e == a + b exactly (only additions: nothing
    for a compiler to contract)."""
    s = a + b
    z = s - a
    return wp.vec2(s, (a - (s - z)) + (b - z))


@wp.kernel(enable_backward=False)
def reduce_compensated(x: wp.array[wp.float32], pairs: wp.array[wp.vec2], n: int, stride: int, items: int,
                       contiguous: int):
    """Compensated sum (Ogita, Rump & Oishi 2005, "Sum2"), pass 1 as reduce.cl: each work-item
    folds its items by TwoSum into (sum, error)."""
    gid = wp.tid()
    base = gid
    step = stride
    if contiguous != 0:
        base = gid * items
        step = 1
    total = wp.float32(0.0)
    err = wp.float32(0.0)
    for k in range(items):
        i = base + k * step
        if i < n:
            t = two_sum(total, x[i])
            total = t[0]
            err += t[1]
    pairs[gid] = wp.vec2(total, err)


@wp.kernel(enable_backward=False)
def fold_compensated_pairs(pairs: wp.array[wp.vec2], m: int, half: int):
    """One level of pass 2, in place: pair i takes in pair i + half (half = ceil(m / 2)), sums by
    TwoSum and errors added. Threads write below m - half <= half and read their own index and
    one at or above half, which nobody writes, so the level needs no barrier; log2 levels in all
    (Warp's tile reductions cannot carry the error terms)."""
    i = wp.tid()
    a = pairs[i]
    b = pairs[i + half]
    t = two_sum(a[0], b[0])
    pairs[i] = wp.vec2(t[0], (a[1] + b[1]) + t[1])


@wp.kernel(enable_backward=False)
def finish_compensated(pairs: wp.array[wp.vec2], out: wp.array[wp.float32]):
    """The last pair's sum with its error added back."""
    p = pairs[0]
    out[0] = p[0] + p[1]
