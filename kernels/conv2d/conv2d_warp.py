"""General 2-D convolution (correlation) in NVIDIA Warp, mirroring conv2d.cl: clamp-to-edge, the
same tap order (rows j, then columns i, one accumulator).

What conv2d.cl gets as -D macros (RADIUS, GROUP_X/Y, MASK_MODE, MASK_LIST) arrives here as
constants captured by cached kernel factories; each factory builds one named Warp module per
constant set, so a (radius, mode, mask) key compiles once (LLVM on the CPU, NVRTC on CUDA, both
cached on disk by Warp):

- simt_kernels(radius, mode, baked): direct and image, plain 2-D launches (dim = (height, width));
- tile_kernels(radius, mode, baked, gx, gy): local-tile, a tile launch over the work-groups.

Mask modes (geometry.MASK_MODE):
- "global" (1): a flat wp.array of K*K float32 read per tap.
- "constant" (0): Warp has no __constant address space; the nearest honest equivalent is a
  runtime value in the kernel's parameter space (CUDA keeps launch parameters in a constant
  bank): the mask travels by value as one wp.types.vector(K*K) argument.
- "compile-time" (2): the float32 mask is a vector constant emitted into the generated source
  (exact: float32 values round-trip through Python floats). The mask argument stays in the
  signature, unused, so every mode has one launch shape.
"""

import functools
import hashlib
from typing import Any

import warp as wp

# no `from __future__ import annotations` here: Warp resolves the kernels' annotations
# (the closure's mask type MT) at definition time
Baked = tuple  # the float32 mask, row-major, as Python floats
MODES = {"constant": 0, "global": 1, "compile-time": 2}


def mask_type(radius: int) -> Any:
    """The by-value mask vector of the "constant" mode: K*K float32 values, row-major."""
    k = 2 * radius + 1
    return wp.types.vector(length=k * k, dtype=float)


def _module_name(kind: str, radius: int, mode: str, baked: Baked | None, extra: str = "") -> str:
    """A Warp module name unique to the constant set (a baked mask hashed into it)."""
    digest = hashlib.sha1(repr(baked).encode()).hexdigest()[:12] if baked else "runtime"
    return f"conv2d_warp_{kind}_r{radius}_{mode.replace('-', '_')}_{digest}{extra}"


class _Mask:
    """Compile-time facts of one mask mode captured by the factories."""

    def __init__(self, radius: int, mode: str, baked: Baked | None):
        if mode not in MODES:
            raise ValueError(f"unknown mask mode {mode!r}; valid: {', '.join(MODES)}")
        if (mode == "compile-time") != (baked is not None):
            raise ValueError("a baked mask is given exactly for the compile-time mode")
        self.k = 2 * radius + 1
        if baked is not None and len(baked) != self.k * self.k:
            raise ValueError(f"{len(baked)} baked mask values for radius {radius} (want {self.k * self.k})")
        self.compiled = mode == "compile-time"
        vec = mask_type(radius)
        # the argument type: a by-value vector for "constant", a flat array otherwise
        self.arg_type = vec if mode == "constant" else wp.array[wp.float32]
        self.baked = wp.constant(vec(*baked)) if baked is not None else wp.constant(vec())


@functools.cache
def simt_kernels(radius: int, mode: str, baked: Baked | None = None) -> dict[str, Any]:
    """conv2d_direct and conv2d_image of conv2d.cl for one radius and mask mode, in one Warp
    module. Threads are (y, x) = wp.tid()."""
    m = _Mask(radius, mode, baked)
    k, compiled, baked_m, MT = m.k, m.compiled, m.baked, m.arg_type

    @wp.func
    def tap(mask: MT, j: int, i: int) -> wp.float32:
        if wp.static(compiled):
            return baked_m[j * k + i]
        return mask[j * k + i]

    @wp.kernel(module=_module_name("simt", radius, mode, baked), enable_backward=False)
    def conv2d_direct(src: wp.array2d[wp.float32], dst: wp.array2d[wp.float32], mask: MT,
                      width: int, height: int):
        y, x = wp.tid()
        if x >= width or y >= height:
            return
        total = wp.float32(0.0)
        for j in range(k):
            yy = wp.clamp(y + j - radius, 0, height - 1)
            for i in range(k):
                total += tap(mask, j, i) * src[yy, wp.clamp(x + i - radius, 0, width - 1)]
        dst[y, x] = total

    # image: the texture clamps (address mode CLAMP) and point-samples (CLOSEST) at pixel
    # centres in texel coordinates, like CLK_ADDRESS_CLAMP_TO_EDGE | CLK_FILTER_NEAREST.
    @wp.kernel(module=_module_name("simt", radius, mode, baked), enable_backward=False)
    def conv2d_image(src: wp.Texture2D, dst: wp.array2d[wp.float32], mask: MT, width: int, height: int):
        y, x = wp.tid()
        if x >= width or y >= height:
            return
        total = wp.float32(0.0)
        for j in range(k):
            v = wp.float32(y + j - radius) + 0.5
            for i in range(k):
                u = wp.float32(x + i - radius) + 0.5
                total += tap(mask, j, i) * wp.texture_sample(src, wp.vec2f(u, v), dtype=float)
        dst[y, x] = total

    return {"conv2d_direct": conv2d_direct, "conv2d_image": conv2d_image}


@functools.cache
def tile_kernels(radius: int, mode: str, baked: Baked | None, gx: int, gy: int) -> dict[str, Any]:
    """conv2d_local of conv2d.cl: each (gy x gx) group stages a (gy + 2r) x (gx + 2r) window in
    shared memory with wp.tile_load, then every work-item sums its K x K taps from there.

    tile_load cannot clamp (it zero-fills past the end, and a negative offset is out of bounds),
    so the window is the tile plus its apron shifted inside the image at the edges:
    origin = clamp(tile origin - r, 0, side - window). It then still holds every clamped pixel
    the group's taps need, and each tap clamps its image coordinate before indexing the window.
    The image must be at least the window on each side (setup skips otherwise). Launch with
    wp.launch_tiled(dim=(groups_y, groups_x), block_dim=gx * gy); work-items are "virtual
    lanes" range(lane, gx * gy, wp.block_dim()): one each on CUDA, the whole group in turn on
    the CPU (block_dim 1)."""
    m = _Mask(radius, mode, baked)
    k, compiled, baked_m, MT = m.k, m.compiled, m.baked, m.arg_type
    span_x, span_y, items = gx + 2 * radius, gy + 2 * radius, gx * gy

    @wp.func
    def tap(mask: MT, j: int, i: int) -> wp.float32:
        if wp.static(compiled):
            return baked_m[j * k + i]
        return mask[j * k + i]

    @wp.kernel(module=_module_name("tile", radius, mode, baked, f"_{gx}x{gy}"), enable_backward=False)
    def conv2d_local(src: wp.array2d[wp.float32], dst: wp.array2d[wp.float32], mask: MT,
                     width: int, height: int):
        by, bx, lane = wp.tid()
        ox = wp.clamp(bx * gx - radius, 0, width - span_x)
        oy = wp.clamp(by * gy - radius, 0, height - span_y)
        window = wp.tile_load(src, shape=(span_y, span_x), offset=(oy, ox), storage="shared")
        for v in range(lane, items, wp.block_dim()):
            x = bx * gx + v % gx
            y = by * gy + v // gx
            if x < width and y < height:
                total = wp.float32(0.0)
                for j in range(k):
                    wy = wp.clamp(y + j - radius, 0, height - 1) - oy
                    for i in range(k):
                        total += tap(mask, j, i) * window[wy, wp.clamp(x + i - radius, 0, width - 1) - ox]
                dst[y, x] = total

    return {"conv2d_local": conv2d_local}
