"""Separable Gaussian blur in NVIDIA Warp, mirroring blur.cl (clamp-to-edge, the same tap order).

What blur.cl gets as -D macros (RADIUS, GROUP_X/Y, WEIGHTS_MODE, WEIGHT_LIST) arrives here as
constants captured by cached kernel factories. Each factory builds one named Warp module holding
every kernel of one constant set, so a key compiles once (LLVM on the CPU, NVRTC on CUDA; both
cached on disk by Warp):

- simt_kernels(radius, mode, baked, pixel): direct-2d, separable-global and image passes, plain
  2-D SIMT launches (dim = (height, ceil(width / items))); each thread writes `items` consecutive
  pixels along x (a runtime argument, so the items axis costs no recompiles);
- linear_kernels(radius, mode, baked_merged, pixel): the linear-sampling passes (bilinear fetches
  of merged tap pairs), SIMT like the image passes;
- tile_kernels(radius, mode, baked, gx, gy, pixel, items): the separable-local and fused-local
  kernels, tile launches; items is compile-time there (it shapes the tiles);
- sliding_kernels(radius, mode, baked, pixel, items): sliding-private, a SIMT launch over
  (ceil(height / strip), ceil(width / items)) with a private window of TAPS row-blurred values
  per pixel; items is compile-time (it sizes the window), strip a runtime argument.

Pixel storage (`pixel`): r32f is a float32 array2d; rgba32f an array2d of wp.vec4 and rgba8 an
array2d of wp.vec4ub (views of the interleaved (h, w, 4) data). Sums are always float32 (a vec4 for
RGBA, channels blurred independently); uint8 results are rounded to nearest even and saturated
like OpenCL's convert_uchar4_sat_rte. The intermediate image of two-pass variants is float32
(a vec4 per pixel for RGBA). All of this goes through the overloaded `as_value` / `store` below.

Weights modes (geometry.WEIGHTS_MODE):
- "global" (1): a wp.array of float32 read per tap.
- "constant" (0): Warp has no __constant address space. The nearest honest equivalent is a
  runtime value in the kernel's parameter space (CUDA keeps launch parameters in a constant
  bank): the weights travel by value as one wp.types.vector(TAPS) kernel argument. nvcc may
  still copy a dynamically indexed parameter vector to local memory; that is Warp's lowering.
- "compile-time" (2): the float32 weights are a vector constant captured by the closure and
  emitted into the generated source (exact: float32 values round-trip through Python floats).
  The weights-array argument stays in the signature, unused, so every mode has one launch shape.
linear-sampling flattens its (offset, weight) pairs into one vector of 2 * MERGED floats
[o0, w0, o1, w1, ...] and passes it the same three ways.
"""

import functools
import hashlib
from typing import Any

import warp as wp

# no `from __future__ import annotations` here: Warp resolves the kernels' annotations
# (the closure's weights type WT, the pixel's array types) at definition time
Baked = tuple  # float32 weights as Python floats
MODES = {"constant": 0, "global": 1, "compile-time": 2}
PIXELS = ("r32f", "rgba32f", "rgba8")


# ---- pixel storage: overloads picked by Warp from the argument types ------------------------

@wp.func
def as_value(v: wp.float32) -> wp.float32:
    return v


@wp.func
def as_value(v: wp.vec4) -> wp.vec4:  # noqa: F811 (a Warp overload, not a redefinition)
    return v


@wp.func
def as_value(v: wp.vec4ub) -> wp.vec4:  # noqa: F811
    return wp.vec4(v)


@wp.func
def store(dst: wp.array2d[wp.float32], y: int, x: int, v: wp.float32):
    dst[y, x] = v


@wp.func
def store(dst: wp.array2d[wp.vec4], y: int, x: int, v: wp.vec4):  # noqa: F811
    dst[y, x] = v


@wp.func
def store(dst: wp.array2d[wp.vec4ub], y: int, x: int, v: wp.vec4):  # noqa: F811
    # round half to even, then saturate: convert_uchar4_sat_rte of blur.cl
    lo = wp.vec4(0.0)
    hi = wp.vec4(255.0)
    rounded = wp.vec4(wp.rint(v[0]), wp.rint(v[1]), wp.rint(v[2]), wp.rint(v[3]))
    dst[y, x] = wp.vec4ub(wp.max(lo, wp.min(hi, rounded)))


class _Pixel:
    """Compile-time facts of one pixel storage: the array types kernels take, the float type
    they sum in, and how a texture of it is sampled (uint8 textures read normalised)."""

    def __init__(self, pixel: str):
        if pixel not in PIXELS:
            raise ValueError(f"unknown pixel storage {pixel!r}; valid: {', '.join(PIXELS)}")
        stored = {"r32f": wp.float32, "rgba32f": wp.vec4, "rgba8": wp.vec4ub}[pixel]
        self.value = wp.float32 if pixel == "r32f" else wp.vec4
        self.image = wp.array2d[stored]  # source and result
        self.middle = wp.array2d[self.value]  # the float32 intermediate
        self.sample = float if pixel == "r32f" else wp.vec4  # texture_sample's dtype
        self.scale = 255.0 if pixel == "rgba8" else 1.0  # back from the normalised [0, 1] reads


def vector_type(length: int) -> Any:
    """A by-value float32 vector kernel argument (the "constant" weights mode)."""
    return wp.types.vector(length=length, dtype=float)


def weights_type(radius: int) -> Any:
    """The by-value weights vector of the "constant" mode: 2 radius + 1 float32 values."""
    return vector_type(2 * radius + 1)


def merged_count(radius: int) -> int:
    """Bilinear fetches per pass of linear-sampling: the centre tap plus ceil(r / 2) per side
    (the length of the spec's merged_taps())."""
    return 1 + 2 * ((radius + 1) // 2)


def _module_name(kind: str, radius: int, mode: str, baked: Baked | None,
                 extra: str = "") -> str:
    """A Warp module name unique to the constant set (baked weights hashed into it)."""
    digest = hashlib.sha1(repr(baked).encode()).hexdigest()[:12] if baked else "runtime"
    return f"blur_warp_{kind}_r{radius}_{mode.replace('-', '_')}_{digest}{extra}"


class _Weights:
    """Compile-time facts of one weights mode captured by the factories: `length` float32
    values (the taps, or the flattened merged pairs of linear-sampling)."""

    def __init__(self, length: int, mode: str, baked: Baked | None):
        if mode not in MODES:
            raise ValueError(f"unknown weights mode {mode!r}; valid: {', '.join(MODES)}")
        if (mode == "compile-time") != (baked is not None):
            raise ValueError("baked weights are given exactly for the compile-time mode")
        if baked is not None and len(baked) != length:
            raise ValueError(f"{len(baked)} baked weights (want {length})")
        self.code = MODES[mode]
        vec = vector_type(length)
        # the argument type: a by-value vector for "constant", an array otherwise
        self.arg_type = vec if mode == "constant" else wp.array[wp.float32]
        self.baked = wp.constant(vec(*baked)) if baked is not None else wp.constant(vec())


def _weight_func(w: _Weights) -> Any:
    """weight(weights, k): the k-th value from the argument, or from the baked constant."""
    compiled, baked_w, WT = w.code == 2, w.baked, w.arg_type

    @wp.func
    def weight(weights: WT, k: int) -> wp.float32:
        if wp.static(compiled):
            return baked_w[k]
        return weights[k]

    return weight


@functools.cache
def simt_kernels(radius: int, mode: str, baked: Baked | None = None, pixel: str = "r32f") -> dict[str, Any]:
    """blur_direct, blur_rows, blur_columns, blur_rows_image, blur_columns_image of blur.cl
    for one radius, weights mode and pixel storage, in one Warp module. Threads are
    (y, column of `items` pixels) = wp.tid()."""
    w, p = _Weights(2 * radius + 1, mode, baked), _Pixel(pixel)
    taps, WT, weight = 2 * radius + 1, w.arg_type, _weight_func(w)
    IT, MT, VT, SAMPLE, scale = p.image, p.middle, p.value, p.sample, p.scale
    name = _module_name("simt", radius, mode, baked, f"_{pixel}")

    @wp.kernel(module=name, enable_backward=False)
    def blur_direct(src: IT, dst: IT, weights: WT, width: int, height: int, items: int):
        y, xt = wp.tid()
        for item in range(items):
            x = xt * items + item
            if x < width and y < height:
                total = VT(0.0)
                for j in range(taps):
                    yy = wp.clamp(y + j - radius, 0, height - 1)
                    row = VT(0.0)
                    for i in range(taps):
                        row += weight(weights, i) * as_value(src[yy, wp.clamp(x + i - radius, 0, width - 1)])
                    total += weight(weights, j) * row
                store(dst, y, x, total)

    @wp.kernel(module=name, enable_backward=False)
    def blur_rows(src: IT, dst: MT, weights: WT, width: int, height: int, items: int):
        y, xt = wp.tid()
        for item in range(items):
            x = xt * items + item
            if x < width and y < height:
                total = VT(0.0)
                if x >= radius and x + radius < width:  # interior: unclamped, as blur.cl
                    for i in range(taps):
                        total += weight(weights, i) * as_value(src[y, x + i - radius])
                else:
                    for i in range(taps):
                        total += weight(weights, i) * as_value(src[y, wp.clamp(x + i - radius, 0, width - 1)])
                dst[y, x] = total

    @wp.kernel(module=name, enable_backward=False)
    def blur_columns(src: MT, dst: IT, weights: WT, width: int, height: int, items: int):
        y, xt = wp.tid()
        for item in range(items):
            x = xt * items + item
            if x < width and y < height:
                total = VT(0.0)
                if y >= radius and y + radius < height:  # interior: the same taps, same order, unclamped
                    for j in range(taps):
                        total += weight(weights, j) * src[y + j - radius, x]
                else:
                    for j in range(taps):
                        total += weight(weights, j) * src[wp.clamp(y + j - radius, 0, height - 1), x]
                store(dst, y, x, total)

    # image: the texture clamps (address mode CLAMP) and point-samples (CLOSEST) at pixel
    # centres in texel coordinates, like CLK_ADDRESS_CLAMP_TO_EDGE | CLK_FILTER_NEAREST.
    # uint8 textures read normalised to [0, 1]: `scale` brings them back to 0..255.
    @wp.kernel(module=name, enable_backward=False)
    def blur_rows_image(src: wp.Texture2D, dst: MT, weights: WT, width: int, height: int, items: int):
        y, xt = wp.tid()
        v = wp.float32(y) + 0.5
        for item in range(items):
            x = xt * items + item
            if x < width and y < height:
                total = VT(0.0)
                for i in range(taps):
                    u = wp.float32(x + i - radius) + 0.5
                    total += weight(weights, i) * wp.texture_sample(src, wp.vec2f(u, v), dtype=SAMPLE)
                dst[y, x] = total * scale

    @wp.kernel(module=name, enable_backward=False)
    def blur_columns_image(src: wp.Texture2D, dst: IT, weights: WT, width: int, height: int, items: int):
        y, xt = wp.tid()
        for item in range(items):
            x = xt * items + item
            if x < width and y < height:
                total = VT(0.0)
                u = wp.float32(x) + 0.5
                for j in range(taps):
                    v = wp.float32(y + j - radius) + 0.5
                    total += weight(weights, j) * wp.texture_sample(src, wp.vec2f(u, v), dtype=SAMPLE)
                store(dst, y, x, total)

    return {"blur_direct": blur_direct, "blur_rows": blur_rows, "blur_columns": blur_columns,
            "blur_rows_image": blur_rows_image, "blur_columns_image": blur_columns_image}


@functools.cache
def linear_kernels(radius: int, mode: str, baked: Baked | None = None, pixel: str = "r32f") -> dict[str, Any]:
    """blur_rows_linear / blur_columns_linear of blur.cl: MERGED bilinear fetches per pass at
    (x + 0.5 + offset, y + 0.5), the textures filtering LINEAR with CLAMP addressing. The
    weights are the flattened (offset, weight) pairs of the spec's merged_taps()."""
    merged = merged_count(radius)
    w, p = _Weights(2 * merged, mode, baked), _Pixel(pixel)
    WT, weight = w.arg_type, _weight_func(w)
    IT, MT, VT, SAMPLE, scale = p.image, p.middle, p.value, p.sample, p.scale
    name = _module_name("linear", radius, mode, baked, f"_{pixel}")

    @wp.kernel(module=name, enable_backward=False)
    def blur_rows_linear(src: wp.Texture2D, dst: MT, weights: WT, width: int, height: int, items: int):
        y, xt = wp.tid()
        v = wp.float32(y) + 0.5
        for item in range(items):
            x = xt * items + item
            if x < width and y < height:
                total = VT(0.0)
                for k in range(merged):
                    u = wp.float32(x) + 0.5 + weight(weights, 2 * k)
                    total += weight(weights, 2 * k + 1) * wp.texture_sample(src, wp.vec2f(u, v), dtype=SAMPLE)
                dst[y, x] = total * scale

    @wp.kernel(module=name, enable_backward=False)
    def blur_columns_linear(src: wp.Texture2D, dst: IT, weights: WT, width: int, height: int, items: int):
        y, xt = wp.tid()
        for item in range(items):
            x = xt * items + item
            if x < width and y < height:
                total = VT(0.0)
                u = wp.float32(x) + 0.5
                for k in range(merged):
                    v = wp.float32(y) + 0.5 + weight(weights, 2 * k)
                    total += weight(weights, 2 * k + 1) * wp.texture_sample(src, wp.vec2f(u, v), dtype=SAMPLE)
                store(dst, y, x, total)

    return {"blur_rows_linear": blur_rows_linear, "blur_columns_linear": blur_columns_linear}


def fused_band_length(radius: int, gx: int, gy: int, items: int = 1) -> int:
    """Elements of fused-local's row-blurred band: (gy + 2r) rows of gx * items pixels, rounded
    up to whole rounds of gx * gy work-items so that every work-item writes once per round
    (see tile_kernels)."""
    lanes = gx * gy
    return -(-(gy + 2 * radius) * gx * items // lanes) * lanes


@functools.cache
def tile_kernels(radius: int, mode: str, baked: Baked | None, gx: int,
                 gy: int, pixel: str = "r32f", items: int = 1) -> dict[str, Any]:
    """blur_rows_local / blur_columns_local / blur_fused_local of blur.cl: each group of
    gx x gy work-items stages its tile of (gx * items) x gy pixels plus the apron in shared
    memory, then every work-item sums the taps of its `items` consecutive pixels along x from
    there (items is compile-time here: it shapes the tiles).

    tile_load zero-fills past the end and cannot clamp, so the apron is gathered through a
    precomputed index array of clamped positions (tile_load_indexed along the blurred axis):
    `clamped[i] = clamp(i - radius, 0, n - 1)`. Rows (columns) past the image edge on the
    other axis read as zero and belong to idle work-items only. Launch with
    wp.launch_tiled(dim=(groups_y, groups_x), block_dim=gx * gy); work-items are "virtual
    lanes" range(lane, gx * gy, wp.block_dim()): one each on CUDA, the whole group in turn on
    the CPU (block_dim 1)."""
    w, p = _Weights(2 * radius + 1, mode, baked), _Pixel(pixel)
    taps, WT, weight = 2 * radius + 1, w.arg_type, _weight_func(w)
    IT, MT, VT = p.image, p.middle, p.value
    name = _module_name("tile", radius, mode, baked, f"_{gx}x{gy}_{pixel}_i{items}")
    tile_w = gx * items  # pixels along x one group covers
    span_x, span_y, lanes = tile_w + 2 * radius, gy + 2 * radius, gx * gy
    band = fused_band_length(radius, gx, gy, items)

    @wp.kernel(module=name, enable_backward=False)
    def blur_rows_local(src: IT, dst: MT, weights: WT, clamped: wp.array[wp.int32], width: int, height: int):
        by, bx, lane = wp.tid()
        columns = wp.tile_load(clamped, shape=span_x, offset=bx * tile_w, storage="shared")
        tile = wp.tile_load_indexed(src, columns, shape=(gy, span_x), offset=(by * gy, 0),
                                    axis=1, storage="shared")
        for v in range(lane, lanes, wp.block_dim()):
            ly = v // gx
            y = by * gy + ly
            for item in range(items):
                tx = (v % gx) * items + item
                x = bx * tile_w + tx
                if x < width and y < height:
                    total = VT(0.0)
                    for i in range(taps):
                        total += weight(weights, i) * as_value(tile[ly, tx + i])
                    dst[y, x] = total

    @wp.kernel(module=name, enable_backward=False)
    def blur_columns_local(src: MT, dst: IT, weights: WT, clamped: wp.array[wp.int32], width: int, height: int):
        by, bx, lane = wp.tid()
        rows = wp.tile_load(clamped, shape=span_y, offset=by * gy, storage="shared")
        tile = wp.tile_load_indexed(src, rows, shape=(span_y, tile_w), offset=(0, bx * tile_w),
                                    axis=0, storage="shared")
        for v in range(lane, lanes, wp.block_dim()):
            ly = v // gx
            y = by * gy + ly
            for item in range(items):
                tx = (v % gx) * items + item
                x = bx * tile_w + tx
                if x < width and y < height:
                    total = VT(0.0)
                    for j in range(taps):
                        total += weight(weights, j) * tile[ly + j, tx]
                    store(dst, y, x, total)

    # fused-local. tile_load_indexed gathers along one axis only, so the two axes clamp in two
    # ways: columns through the clamped index table (as blur_rows_local), rows by a window of
    # span_y rows shifted to lie inside the image (top = clamp(by * gy - r, 0, h - span_y)),
    # which holds the clamped row of every tap; the column pass clamps its row indices. The
    # row-blurred band goes into a second shared tile (flat, row-major) by element writes. Each
    # such write ends in a block-wide barrier (Warp syncs after a shared-tile element assign), so
    # every lane must execute the same writes: the band is padded to `band` elements, whole
    # rounds of gx * gy = block_dim (one element per round on the CPU), and the pad elements
    # repeat pixels of the last staged row (never read).
    @wp.kernel(module=name, enable_backward=False)
    def blur_fused_local(src: IT, dst: IT, weights: WT, clamped: wp.array[wp.int32], width: int, height: int):
        by, bx, lane = wp.tid()
        top = wp.max(0, wp.min(by * gy - radius, height - span_y))
        columns = wp.tile_load(clamped, shape=span_x, offset=bx * tile_w, storage="shared")
        tile = wp.tile_load_indexed(src, columns, shape=(span_y, span_x), offset=(top, 0),
                                    axis=1, storage="shared")
        rows = wp.tile_zeros(shape=band, dtype=VT, storage="shared")
        for base in range(0, band, wp.block_dim()):
            v = base + lane
            tx = v % tile_w
            ty = v // tile_w
            staged = wp.min(ty, span_y - 1)
            total = VT(0.0)
            for i in range(taps):
                total += weight(weights, i) * as_value(tile[staged, tx + i])
            rows[v] = total
        for v in range(lane, lanes, wp.block_dim()):
            ly = v // gx
            y = by * gy + ly
            for item in range(items):
                tx = (v % gx) * items + item
                x = bx * tile_w + tx
                if x < width and y < height:
                    total = VT(0.0)
                    for j in range(taps):
                        row = wp.clamp(y + j - radius, 0, height - 1) - top
                        total += weight(weights, j) * rows[row * tile_w + tx]
                    store(dst, y, x, total)

    return {"blur_rows_local": blur_rows_local, "blur_columns_local": blur_columns_local,
            "blur_fused_local": blur_fused_local}


def window_type(radius: int, pixel: str, items: int) -> Any:
    """sliding-private's private window: TAPS row-blurred values for each of `items` pixels,
    slot j * items + o holding input row y - radius + j of pixel o."""
    return slots_type((2 * radius + 1) * items, pixel)


def slots_type(slots: int, pixel: str) -> Any:
    """`slots` pixel values in registers: a float32 vector for r32f, a slots x 4 float32 matrix
    (one vec4 row per slot) for RGBA. Fixed-size value types indexed by constants only (every
    loop over them is unrolled), so they compile to registers."""
    if pixel == "r32f":
        return vector_type(slots)
    return wp.types.matrix(shape=(slots, 4), dtype=wp.float32)


@functools.cache
def sliding_kernels(radius: int, mode: str, baked: Baked | None = None, pixel: str = "r32f",
                    items: int = 1, shared_loads: bool = True) -> dict[str, Any]:
    """blur_sliding_private of blur.cl: one kernel, no intermediate image, no shared memory.
    Thread (strip, column) = wp.tid() walks down `strip` output rows (a runtime argument) for
    its `items` consecutive pixels (compile-time: it sizes the window) and keeps the last TAPS
    row-blurred values of each pixel in a private window (window_type). Per output row it shifts
    the window by one row, blurs one new input row into the last slot (in the interior the items'
    row blurs share one load of their taps + items - 1 input pixels unless shared_loads is off,
    row_loads=per-tap: then each blurs its own taps) and sums the TAPS slots:
    the same taps in the same order as blur_rows + blur_columns, so the result equals
    separable-global bit for bit. The 2r rows above the strip are blurred first (the prologue is
    the same loop, without the store). Every loop over taps, items or window slots has a
    wp.static bound (and the module's max_unroll covers them), so it unrolls, and the window is
    only ever indexed by constants."""
    w, p = _Weights(2 * radius + 1, mode, baked), _Pixel(pixel)
    taps, WT, weight = 2 * radius + 1, w.arg_type, _weight_func(w)
    IT, VT = p.image, p.value
    WIN = window_type(radius, pixel, items)
    ROW = slots_type(taps + items - 1, pixel)  # the input pixels the `items` row blurs share
    slots = taps * items
    kept = slots - items  # slots that survive a shift by one row
    name = _module_name("sliding", radius, mode, baked, f"_{pixel}_i{items}" + ("" if shared_loads else "_per_tap"))

    @wp.func
    def row_blur(src: IT, yy: int, x: int, width: int, weights: WT) -> VT:
        """Input row yy blurred along x at pixel x: unclamped in the interior, as blur_rows."""
        total = VT(0.0)
        if x >= radius and x + radius < width:
            for i in range(wp.static(taps)):
                total += weight(weights, i) * as_value(src[yy, x + i - radius])
        else:
            for i in range(wp.static(taps)):
                total += weight(weights, i) * as_value(src[yy, wp.clamp(x + i - radius, 0, width - 1)])
        return total

    @wp.kernel(module=name, enable_backward=False)
    def blur_sliding_private(src: IT, dst: IT, weights: WT, width: int, height: int, strip: int):
        ys, xt = wp.tid()
        x0 = xt * items
        y0 = ys * strip
        if x0 >= width or y0 >= height:
            return
        y_end = wp.min(y0 + strip, height)
        window = WIN()
        # y runs over the 2r prologue rows first: each step brings input row y + r into the window
        for y in range(y0 - 2 * radius, y_end):
            for k in range(wp.static(kept)):
                window[k] = window[k + items]
            yy = wp.clamp(y + radius, 0, height - 1)
            if wp.static(shared_loads) and x0 >= radius and x0 + items - 1 + radius < width:
                # interior: the items' row blurs share one load of their taps + items - 1 input
                # pixels (blur.cl's row_blur), each summed in row_blur's order: the same bits
                row = ROW()
                for i in range(wp.static(taps + items - 1)):
                    row[i] = as_value(src[yy, x0 + i - radius])
                for o in range(wp.static(items)):
                    blurred = VT(0.0)
                    for i in range(wp.static(taps)):
                        blurred += weight(weights, i) * row[o + i]
                    window[kept + o] = blurred
            else:
                for o in range(wp.static(items)):
                    if x0 + o < width:
                        window[kept + o] = row_blur(src, yy, x0 + o, width, weights)
            if y >= y0:
                for o in range(wp.static(items)):
                    if x0 + o < width:
                        total = VT(0.0)
                        for j in range(wp.static(taps)):
                            total += weight(weights, j) * window[j * items + o]
                        store(dst, y, x0 + o, total)

    # Loops with a wp.static bound unroll whatever their length in recent Warp; max_unroll makes
    # the constant-bound loops unroll where that rule does not exist (this module only).
    blur_sliding_private.module.options["max_unroll"] = max(16, kept, slots)
    return {"blur_sliding_private": blur_sliding_private}
