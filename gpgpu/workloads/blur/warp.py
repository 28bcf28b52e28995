"""blur in NVIDIA Warp (kernels/blur/blur_warp.py), the passes and tap order of blur.cl.

Launch geometry: the SIMT variants (direct-2d, separable-global, image, linear-sampling) launch
dim = (size, ceil(size / items_per_thread)) threads (y, x), each thread writing items_per_thread
consecutive pixels along x; on CUDA block_dim is gx * gy of the group axis, but Warp flattens a
2-D launch, so a block is gx * gy consecutive threads of one row, not a gx x gy rectangle
(launch_shape says so). sliding-private is SIMT too, over dim = (ceil(size / strip_rows),
ceil(size / items_per_thread)): each thread walks down strip_rows rows of its pixels with the
row-blurred window in private memory. separable-local and fused-local are tile launches of (groups_y,
groups_x) blocks that really cover (gx * items_per_thread) x gy pixels. On warp:cpu a kernel runs on one thread
(effective block_dim 1), so the group axis only shapes the local tiles there and every group
value is accepted. Warp and the kernels are imported inside setup, so listing this module's
variants works without Warp installed.

Pixel storage: r32f is a float32 (h, w) array; rgba32f and rgba8 keep the interleaved (h, w, 4)
layout of the input and the kernels see it as an (h, w) array of wp.vec4 / wp.vec4ub (views,
no copies). The intermediate image of two-pass variants is float32 (a vec4 per RGBA pixel).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np

from gpgpu.backends import kernelsrc, occupancy
from gpgpu.errors import Skip
from gpgpu.workloads.blur import CHANNELS, WORKLOAD, merged_taps, own_traffic
from gpgpu.workloads.blur.geometry import (
    grid,
    items_per_thread,
    require_local_memory,
    require_pixel,
)
from gpgpu.workloads.common import group_shape, parse_group
from gpgpu.workloads.spec import Cell, Launch, Traffic

PASSES = {"direct-2d": ("blur_direct",), "separable-global": ("blur_rows", "blur_columns"),
          "separable-local": ("blur_rows_local", "blur_columns_local"),
          "fused-local": ("blur_fused_local",),
          "sliding-private": ("blur_sliding_private",),
          "image": ("blur_rows_image", "blur_columns_image"),
          "linear-sampling": ("blur_rows_linear", "blur_columns_linear")}
PIXELS = ("r32f", "rgba32f", "rgba8")
POISON = {np.dtype(np.float32): np.nan, np.dtype(np.uint8): 255}  # unwritten pixels fail the check


def setup(cell: Cell, device, inputs: dict) -> Launch:
    """Record the variant's passes; `run` replays them (enqueue-only on CUDA)."""
    image = inputs["image"]
    pixel = require_pixel(cell, PIXELS, "Warp")
    items = items_per_thread(cell, tuple(PASSES), "Warp")
    gx, gy = _group(cell, device, items)
    block_dim = device.effective_block_dim(gx * gy)
    values = _weight_values(cell, inputs)
    weights = _weights_arg(cell, device, values)
    kernels = _kernels(cell, values, gx, gy, pixel, items)
    if WORKLOAD.trait(cell, "image"):
        src: Any = TextureInput(device, image, cell.p["host_memory"], _filter(cell, device))
    else:
        src = device.input_buffer(image, cell.p["host_memory"])
    out = device.empty(image.shape, image.dtype)
    device.fill(out, POISON[image.dtype])  # poisoned: a pass that writes nothing fails the check
    io = (_pixels(device, src.arg, pixel), _pixels(device, out, pixel))
    if WORKLOAD.trait(cell, "local"):
        run = _local_passes(cell, device, kernels, io, weights, gx, gy, items)
    elif cell.variant == "sliding-private":
        run = _sliding_pass(cell, device, kernels[0], io, weights, gx * gy, items)
    else:
        run = _simt_passes(cell, device, kernels, io, weights, gx * gy, items)

    def download() -> np.ndarray:
        return device.download(out, image.shape, image.dtype)

    def end_to_end() -> None:
        src.upload()
        run()
        download()

    shared = _shared_bytes(cell, gx, gy, items)
    return Launch(
        run=run,
        outputs=lambda: {"image": download()},
        end_to_end=end_to_end,
        own_traffic=_own_traffic(cell, gx, gy, items),
        occupancy=occupancy.describe(device.info, gx * gy, None, shared, block_dim=block_dim,
                                     shared_bytes_source="estimate"),
        launch_shape=_launch_shape(cell, gx, gy, block_dim, items, len(values)),
    )


def _group(cell: Cell, device, items: int) -> tuple[int, int]:
    """The group axis: checked against CUDA's limits; on the CPU any shape runs (one thread).
    A tile is gx * items pixels wide."""
    info = device.info
    if info.kind == "cpu":
        return parse_group(cell.p["group"])
    gx, gy = group_shape(cell.p["group"], info.max_work_group_size, info.max_work_item_sizes)
    if WORKLOAD.trait(cell, "local"):
        require_local_memory(cell, gx * items, gy, info.local_mem_bytes)
    return gx, gy


def _weight_values(cell: Cell, inputs: dict) -> np.ndarray:
    """The float32 values the kernels read: the taps, or linear-sampling's merged
    (offset, weight) pairs flattened to [o0, w0, o1, w1, ...]."""
    if not WORKLOAD.trait(cell, "linear"):
        return inputs["weights"].astype(np.float32)
    if cell.p["data"] == "integer":
        raise Skip("linear-sampling rounds tap positions in the filter: the exact integer case does not apply")
    return merged_taps(inputs["weights64"]).astype(np.float32).reshape(-1)


def _kernels(cell: Cell, values: np.ndarray, gx: int, gy: int, pixel: str, items: int) -> list[Any]:
    """The variant's kernels from the factory keyed by its compile-time constants."""
    blur_warp = kernelsrc.warp_module("blur/blur_warp.py")

    r, mode = cell.p["radius"], cell.p["weights"]
    # float(np.float32) is exact, so the baked constants equal the buffer bit for bit
    baked = tuple(float(w) for w in values) if mode == "compile-time" else None
    if WORKLOAD.trait(cell, "local"):
        table = blur_warp.tile_kernels(r, mode, baked, gx, gy, pixel, items)
    elif WORKLOAD.trait(cell, "linear"):
        table = blur_warp.linear_kernels(r, mode, baked, pixel)
    elif cell.variant == "sliding-private":
        table = blur_warp.sliding_kernels(r, mode, baked, pixel, items, cell.p["row_loads"] == "shared")
    else:
        table = blur_warp.simt_kernels(r, mode, baked, pixel)
    return [table[name] for name in PASSES[cell.variant]]


def _weights_arg(cell: Cell, device, values: np.ndarray) -> Any:
    """"constant": the values by value in the kernel's parameter space (Warp has no constant
    memory space; see blur_warp); otherwise a device array ("compile-time" leaves it unused)."""
    if cell.p["weights"] == "constant":
        blur_warp = kernelsrc.warp_module("blur/blur_warp.py")

        return blur_warp.vector_type(len(values))(*[float(w) for w in values])
    return device.input_buffer(values, "copy").arg


def _pixels(device, array, pixel: str) -> Any:
    """What the kernels take: the (h, w) float32 array itself, or the interleaved (h, w, 4)
    RGBA array seen as (h, w) vectors. Textures pass through."""
    wp = device.wp
    if pixel == "r32f" or not isinstance(array, wp.array):
        return array
    return array.view(wp.vec4ub if pixel == "rgba8" else wp.vec4)


def _middle(device, side: int, pixel: str) -> Any:
    """The float32 intermediate of two-pass variants (a vec4 per RGBA pixel), poisoned."""
    wp = device.wp
    middle = wp.empty((side, side), dtype=wp.float32 if pixel == "r32f" else wp.vec4, device=device.dev)
    middle.fill_(np.nan)
    return middle


def _simt_passes(cell: Cell, device, kernels: list[Any], io: tuple[Any, Any], weights,
                 block_dim: int, items: int) -> Callable[[], None]:
    """direct-2d (one pass), separable-global, image and linear-sampling (row pass, then
    column pass); each thread writes `items` pixels along x."""
    side, pixel = cell.p["size"], cell.p.get("pixel", "r32f")
    src, out = io
    dims = [side, math.ceil(side / items)]
    tail = [weights, side, side, items]
    if len(kernels) == 1:
        return _replay([device.launch(kernels[0], dims, [src, out, *tail], block_dim)])
    middle = _middle(device, side, pixel)
    if not WORKLOAD.trait(cell, "image"):
        return _replay([device.launch(kernels[0], dims, [src, middle, *tail], block_dim),
                        device.launch(kernels[1], dims, [middle, out, *tail], block_dim)])
    # A Warp kernel cannot write a texture: the row pass writes an array that is copied into
    # the texture the column pass samples (one extra device-side copy, counted in own_traffic).
    # The copy goes from scalar float32 (h, w[, 4]) data, which every Texture2D.copy_from takes.
    texture = _texture(device, np.full(_shape(side, pixel), np.nan, np.float32), _filter(cell, device))
    flat = middle if pixel == "r32f" else middle.view(device.wp.float32)
    rows = device.launch(kernels[0], dims, [src, middle, *tail], block_dim)
    columns = device.launch(kernels[1], dims, [texture, out, *tail], block_dim)

    def run() -> None:
        rows.launch()
        texture.copy_from(flat)
        columns.launch()

    return run


def _sliding_pass(cell: Cell, device, kernel: Any, io: tuple[Any, Any], weights, block_dim: int,
                  items: int) -> Callable[[], None]:
    """sliding-private: one launch of dim = (ceil(size / strip_rows), ceil(size / items)), each
    thread walking down strip_rows rows of its `items` pixels (no intermediate image)."""
    side = cell.p["size"]
    src, out = io
    dims = [math.ceil(side / cell.p["strip_rows"]), math.ceil(side / items)]
    return _replay([device.launch(kernel, dims, [src, out, weights, side, side, cell.p["strip_rows"]],
                                  block_dim)])


def _shape(side: int, pixel: str) -> tuple[int, ...]:
    return (side, side) if pixel == "r32f" else (side, side, 4)


def _local_passes(cell: Cell, device, kernels: list[Any], io: tuple[Any, Any], weights, gx: int,
                  gy: int, items: int) -> Callable[[], None]:
    """separable-local and fused-local: tile launches over (groups_y, groups_x), each gathering
    its apron through a table of clamped indices (built once here, the same for every
    iteration); fused-local clamps its rows in the kernel (see blur_warp.tile_kernels)."""
    side, r, pixel = cell.p["size"], cell.p["radius"], cell.p.get("pixel", "r32f")
    src, out = io
    bx, by = grid(cell, gx, gy, items)
    columns = device.input_buffer(_clamped(bx * gx * items, r, side), "copy")
    dims, block_dim = [by, bx], gx * gy
    if cell.variant == "fused-local":
        return _replay([device.launch(kernels[0], dims, [src, out, weights, columns.arg, side, side],
                                      block_dim, tiled=True)])
    middle = _middle(device, side, pixel)
    rows = device.input_buffer(_clamped(by * gy, r, side), "copy")
    commands = [
        device.launch(kernels[0], dims, [src, middle, weights, columns.arg, side, side],
                      block_dim, tiled=True),
        device.launch(kernels[1], dims, [middle, out, weights, rows.arg, side, side],
                      block_dim, tiled=True),
    ]
    return _replay(commands)


def _clamped(covered: int, r: int, side: int) -> np.ndarray:
    """clamped[i] = clamp(i - r, 0, side - 1) for i < covered + 2r: the apron's source pixels."""
    return np.clip(np.arange(covered + 2 * r) - r, 0, side - 1).astype(np.int32)


def _replay(commands: list[Any]) -> Callable[[], None]:
    def run() -> None:
        for command in commands:
            command.launch()

    return run


def _filter(cell: Cell, device) -> Any:
    """CLOSEST for the image variant (CLK_FILTER_NEAREST), LINEAR for linear-sampling."""
    modes = device.wp.TextureFilterMode
    return modes.LINEAR if WORKLOAD.trait(cell, "linear") else modes.CLOSEST


def _texture(device, data: np.ndarray, filter_mode: Any) -> Any:
    """A Texture2D (1 or 4 channels, float32 or normalised uint8) sampled like
    CLK_ADDRESS_CLAMP_TO_EDGE with unnormalised coordinates (texel centres at i + 0.5)."""
    wp = device.wp
    return wp.Texture2D(data, filter_mode=filter_mode, address_mode=wp.TextureAddressMode.CLAMP,
                        normalized_coords=False, device=device.dev)


class TextureInput:
    """The source image as a Texture2D in its own storage (float32, or uint8 read normalised),
    uploaded by copy_from (the only host strategy a texture has: neither a NumPy array nor a
    pinned buffer can back one)."""

    def __init__(self, device, host: np.ndarray, strategy: str, filter_mode: Any):
        if strategy != "copy":
            raise Skip(f"host_memory={strategy}: the texture variants upload into a Texture2D (copy only)")
        self.device, self.host = device, np.ascontiguousarray(host)
        self.arg = _texture(device, self.host, filter_mode)
        # a non-owning wp.array over the NumPy data: the copy source, built once
        self._source = device.wp.array(self.host, device="cpu", copy=False)
        device.synchronize()

    def upload(self) -> None:
        self.arg.copy_from(self._source)


def _own_traffic(cell: Cell, gx: int, gy: int, items: int) -> Traffic:
    """own_traffic() of the spec plus what this implementation adds: the index tables the
    local tiles gather through, and the texture variants' copy of the intermediate into a
    texture."""
    base = own_traffic(cell)
    middle = 4 * CHANNELS[cell.p.get("pixel", "r32f")] * cell.p["size"] ** 2
    if WORKLOAD.trait(cell, "image"):
        return Traffic(base.bytes_read + middle, base.bytes_written + middle, base.flops, base.kind)
    if WORKLOAD.trait(cell, "local"):
        bx, by = grid(cell, gx, gy, items)
        r = cell.p["radius"]
        rows = 0 if cell.variant == "fused-local" else gy + 2 * r
        indices = 4 * bx * by * ((gx * items + 2 * r) + rows)
        return Traffic(base.bytes_read + indices, base.bytes_written, base.flops, base.kind)
    return base


def _shared_bytes(cell: Cell, gx: int, gy: int, items: int) -> int:
    """Estimate (Warp reports no per-kernel resources): the staged tile (width = gx * items
    pixels plus the apron) in the image's storage, fused-local's float row band, and the index
    tiles."""
    width = gx * items
    if not WORKLOAD.trait(cell, "local"):
        return 0
    fused_band_length = kernelsrc.warp_module("blur/blur_warp.py").fused_band_length

    r, pixel = cell.p["radius"], cell.p.get("pixel", "r32f")
    stored = 4 if pixel == "rgba8" else 4 * CHANNELS[pixel]  # rgba8 tiles stay uint8
    value = 4 * CHANNELS[pixel]
    span_x, span_y = width + 2 * r, gy + 2 * r
    if cell.variant == "fused-local":
        return stored * span_y * span_x + value * fused_band_length(r, gx, gy, items) + 4 * span_x
    rows_tile, columns_tile = stored * gy * span_x, value * span_y * width
    return max(rows_tile + 4 * span_x, columns_tile + 4 * span_y)


def _launch_shape(cell: Cell, gx: int, gy: int, block_dim: int, items: int, values: int) -> dict[str, Any]:
    side = cell.p["size"]
    shape: dict[str, Any] = {"group": [gx, gy], "block_dim": block_dim, "items_per_thread": items,
}
    if WORKLOAD.trait(cell, "local"):
        bx, by = grid(cell, gx, gy, items)
        shape.update(tiles=[by, bx], group_pixels=[gx * items, gy], apron="gathered through clamped index tables (tile_load_indexed)")
        if cell.variant == "fused-local":
            shape["apron"] = ("columns through a clamped index table; rows from a window shifted "
                              "inside the image, clamped in the column pass")
    elif cell.variant == "sliding-private":
        strip = cell.p["strip_rows"]
        taps = 2 * cell.p["radius"] + 1
        shape.update(dim=[math.ceil(side / strip), math.ceil(side / items)], strip_rows=strip,
                     group_pixels=[gx * items, gy * strip],
                     block="gx*gy consecutive threads of a row of strips (Warp flattens 2-D launches)",
                     window=f"{taps} x {items} row-blurred values per thread in private memory "
                            f"(a fixed-size Warp {'vector' if cell.p.get('pixel', 'r32f') == 'r32f' else 'matrix'}"
                            f", constant-indexed)")
    else:
        shape.update(dim=[side, math.ceil(side / items)], group_pixels=[gx * items, gy],
                     block="gx*gy consecutive threads of a row (Warp flattens 2-D launches)")
    if WORKLOAD.trait(cell, "image"):
        shape["intermediate"] = "row pass writes an array, copied into a Texture2D for the column pass"
    if WORKLOAD.trait(cell, "linear"):
        shape.update(fetches_per_pass=values // 2)
    return shape


IMPLEMENTATIONS = {name: setup for name in PASSES}
UNSUPPORTED: dict[str, str] = {}
