"""Separable Gaussian blur in NVIDIA Warp, mirroring blur.cl (clamp-to-edge, the same tap order).

What blur.cl gets as -D macros (RADIUS, GROUP_X/Y, WEIGHTS_MODE, WEIGHT_LIST) arrives here as
constants captured by cached kernel factories. Each factory builds one named Warp module holding
every kernel of one constant set, so a (radius, weights) key compiles once (LLVM on the CPU,
NVRTC on CUDA; both cached on disk by Warp):

- simt_kernels(radius, mode, baked): direct-2d, separable-global and image passes, plain 2-D
  SIMT launches (dim = (height, width));
- tile_kernels(radius, mode, baked, gx, gy): the separable-local passes, tile launches.

Weights modes (geometry.WEIGHTS_MODE):
- "global" (1): a wp.array of float32 read per tap.
- "constant" (0): Warp has no __constant address space. The nearest honest equivalent is a
  runtime value in the kernel's parameter space (CUDA keeps launch parameters in a constant
  bank): the weights travel by value as one wp.types.vector(TAPS) kernel argument. nvcc may
  still copy a dynamically indexed parameter vector to local memory; that is Warp's lowering.
- "compile-time" (2): the float32 weights are a vector constant captured by the closure and
  emitted into the generated source (exact: float32 values round-trip through Python floats).
  The weights-array argument stays in the signature, unused, so every mode has one launch shape.
"""

import functools
import hashlib
from typing import Any

import warp as wp

# no `from __future__ import annotations` here: Warp resolves the kernels' annotations
# (the closure's weights type WT) at definition time
Baked = tuple  # float32 weights as Python floats
MODES = {"constant": 0, "global": 1, "compile-time": 2}


def weights_type(radius: int) -> Any:
    """The by-value weights vector of the "constant" mode: 2 radius + 1 float32 values."""
    return wp.types.vector(length=2 * radius + 1, dtype=float)


def _module_name(kind: str, radius: int, mode: str, baked: Baked | None,
                 extra: str = "") -> str:
    """A Warp module name unique to the constant set (baked weights hashed into it)."""
    digest = hashlib.sha1(repr(baked).encode()).hexdigest()[:12] if baked else "runtime"
    return f"blur_warp_{kind}_r{radius}_{mode.replace('-', '_')}_{digest}{extra}"


class _Weights:
    """Compile-time facts of one weights mode captured by the factories."""

    def __init__(self, radius: int, mode: str, baked: Baked | None):
        if mode not in MODES:
            raise ValueError(f"unknown weights mode {mode!r}; valid: {', '.join(MODES)}")
        if (mode == "compile-time") != (baked is not None):
            raise ValueError("baked weights are given exactly for the compile-time mode")
        taps = 2 * radius + 1
        if baked is not None and len(baked) != taps:
            raise ValueError(f"{len(baked)} baked weights for radius {radius} (want {taps})")
        self.taps, self.code = taps, MODES[mode]
        vec = weights_type(radius)
        # the argument type: a by-value vector for "constant", an array otherwise
        self.arg_type = vec if mode == "constant" else wp.array[wp.float32]
        self.baked = wp.constant(vec(*baked)) if baked is not None else wp.constant(vec())


@functools.cache
def simt_kernels(radius: int, mode: str, baked: Baked | None = None) -> dict[str, Any]:
    """blur_direct, blur_rows, blur_columns, blur_rows_image, blur_columns_image of blur.cl
    for one radius and weights mode, in one Warp module. Threads are (y, x) = wp.tid()."""
    w = _Weights(radius, mode, baked)
    taps, compiled, baked_w, WT = w.taps, w.code == 2, w.baked, w.arg_type
    name = _module_name("simt", radius, mode, baked)

    @wp.func
    def weight(weights: WT, k: int) -> wp.float32:
        if wp.static(compiled):
            return baked_w[k]
        return weights[k]

    @wp.kernel(module=name, enable_backward=False)
    def blur_direct(src: wp.array2d[wp.float32], dst: wp.array2d[wp.float32], weights: WT,
                    width: int, height: int):
        y, x = wp.tid()
        if x >= width or y >= height:
            return
        total = wp.float32(0.0)
        for j in range(taps):
            yy = wp.clamp(y + j - radius, 0, height - 1)
            row = wp.float32(0.0)
            for i in range(taps):
                row += weight(weights, i) * src[yy, wp.clamp(x + i - radius, 0, width - 1)]
            total += weight(weights, j) * row
        dst[y, x] = total

    @wp.kernel(module=name, enable_backward=False)
    def blur_rows(src: wp.array2d[wp.float32], dst: wp.array2d[wp.float32], weights: WT,
                  width: int, height: int):
        y, x = wp.tid()
        if x >= width or y >= height:
            return
        total = wp.float32(0.0)
        if x >= radius and x + radius < width:  # interior: unclamped, as blur.cl
            for i in range(taps):
                total += weight(weights, i) * src[y, x + i - radius]
        else:
            for i in range(taps):
                total += weight(weights, i) * src[y, wp.clamp(x + i - radius, 0, width - 1)]
        dst[y, x] = total

    @wp.kernel(module=name, enable_backward=False)
    def blur_columns(src: wp.array2d[wp.float32], dst: wp.array2d[wp.float32], weights: WT,
                     width: int, height: int):
        y, x = wp.tid()
        if x >= width or y >= height:
            return
        total = wp.float32(0.0)
        if y >= radius and y + radius < height:  # interior: the same taps, same order, unclamped
            for j in range(taps):
                total += weight(weights, j) * src[y + j - radius, x]
        else:
            for j in range(taps):
                total += weight(weights, j) * src[wp.clamp(y + j - radius, 0, height - 1), x]
        dst[y, x] = total

    # image: the texture clamps (address mode CLAMP) and point-samples (CLOSEST) at pixel
    # centres in texel coordinates, like CLK_ADDRESS_CLAMP_TO_EDGE | CLK_FILTER_NEAREST.
    @wp.kernel(module=name, enable_backward=False)
    def blur_rows_image(src: wp.Texture2D, dst: wp.array2d[wp.float32], weights: WT,
                        width: int, height: int):
        y, x = wp.tid()
        if x >= width or y >= height:
            return
        total = wp.float32(0.0)
        v = wp.float32(y) + 0.5
        for i in range(taps):
            u = wp.float32(x + i - radius) + 0.5
            total += weight(weights, i) * wp.texture_sample(src, wp.vec2f(u, v), dtype=float)
        dst[y, x] = total

    @wp.kernel(module=name, enable_backward=False)
    def blur_columns_image(src: wp.Texture2D, dst: wp.array2d[wp.float32], weights: WT,
                           width: int, height: int):
        y, x = wp.tid()
        if x >= width or y >= height:
            return
        total = wp.float32(0.0)
        u = wp.float32(x) + 0.5
        for j in range(taps):
            v = wp.float32(y + j - radius) + 0.5
            total += weight(weights, j) * wp.texture_sample(src, wp.vec2f(u, v), dtype=float)
        dst[y, x] = total

    return {"blur_direct": blur_direct, "blur_rows": blur_rows, "blur_columns": blur_columns,
            "blur_rows_image": blur_rows_image, "blur_columns_image": blur_columns_image}


@functools.cache
def tile_kernels(radius: int, mode: str, baked: Baked | None, gx: int,
                 gy: int) -> dict[str, Any]:
    """blur_rows_local / blur_columns_local of blur.cl: each (gy x gx) group stages its tile
    plus the apron in shared memory, then every work-item sums its taps from there.

    tile_load zero-fills past the end and cannot clamp, so the apron is gathered through a
    precomputed index array of clamped positions (tile_load_indexed along the blurred axis):
    `clamped[i] = clamp(i - radius, 0, n - 1)`. Rows (columns) past the image edge on the
    other axis read as zero and belong to idle work-items only. Launch with
    wp.launch_tiled(dim=(groups_y, groups_x), block_dim=gx * gy); work-items are "virtual
    lanes" range(lane, gx * gy, wp.block_dim()): one each on CUDA, the whole group in turn on
    the CPU (block_dim 1)."""
    w = _Weights(radius, mode, baked)
    taps, compiled, baked_w, WT = w.taps, w.code == 2, w.baked, w.arg_type
    name = _module_name("tile", radius, mode, baked, f"_{gx}x{gy}")
    span_x, span_y, items = gx + 2 * radius, gy + 2 * radius, gx * gy

    @wp.func
    def weight(weights: WT, k: int) -> wp.float32:
        if wp.static(compiled):
            return baked_w[k]
        return weights[k]

    @wp.kernel(module=name, enable_backward=False)
    def blur_rows_local(src: wp.array2d[wp.float32], dst: wp.array2d[wp.float32], weights: WT,
                        clamped: wp.array[wp.int32], width: int, height: int):
        by, bx, lane = wp.tid()
        columns = wp.tile_load(clamped, shape=span_x, offset=bx * gx, storage="shared")
        tile = wp.tile_load_indexed(src, columns, shape=(gy, span_x), offset=(by * gy, 0),
                                    axis=1, storage="shared")
        for v in range(lane, items, wp.block_dim()):
            lx = v % gx
            ly = v // gx
            x = bx * gx + lx
            y = by * gy + ly
            if x < width and y < height:
                total = wp.float32(0.0)
                for i in range(taps):
                    total += weight(weights, i) * tile[ly, lx + i]
                dst[y, x] = total

    @wp.kernel(module=name, enable_backward=False)
    def blur_columns_local(src: wp.array2d[wp.float32], dst: wp.array2d[wp.float32], weights: WT,
                           clamped: wp.array[wp.int32], width: int, height: int):
        by, bx, lane = wp.tid()
        rows = wp.tile_load(clamped, shape=span_y, offset=by * gy, storage="shared")
        tile = wp.tile_load_indexed(src, rows, shape=(span_y, gx), offset=(0, bx * gx),
                                    axis=0, storage="shared")
        for v in range(lane, items, wp.block_dim()):
            lx = v % gx
            ly = v // gx
            x = bx * gx + lx
            y = by * gy + ly
            if x < width and y < height:
                total = wp.float32(0.0)
                for j in range(taps):
                    total += weight(weights, j) * tile[ly + j, lx]
                dst[y, x] = total

    return {"blur_rows_local": blur_rows_local, "blur_columns_local": blur_columns_local}
