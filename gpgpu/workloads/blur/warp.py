"""blur in NVIDIA Warp (kernels/blur/blur_warp.py), the passes and tap order of blur.cl.

Launch geometry: the SIMT variants launch dim = (size, size) threads (y, x); on CUDA block_dim is
gx * gy of the group axis, but Warp flattens a 2-D launch, so a block is gx * gy consecutive
threads of one row, not a gx x gy rectangle (launch_shape says so). separable-local is a tile
launch of (groups_y, groups_x) blocks that really covers gx x gy pixels. On warp:cpu a kernel
runs on one thread (effective block_dim 1), so the group axis only shapes the local tiles there
and every group value is accepted. Warp and the kernels are imported inside setup, so listing
this module's variants works without Warp installed.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from gpgpu import occupancy
from gpgpu.errors import Skip
from gpgpu.workloads.blur import own_traffic, parse_group, serial_chain
from gpgpu.workloads.blur.geometry import grid, group_shape, local_tile_bytes, require_local_memory
from gpgpu.workloads.reduce.host import require_host_memory
from gpgpu.workloads.spec import Cell, Launch, Traffic

PASSES = {"direct-2d": ("blur_direct",), "separable-global": ("blur_rows", "blur_columns"),
          "separable-local": ("blur_rows_local", "blur_columns_local"),
          "image": ("blur_rows_image", "blur_columns_image")}


def setup(cell: Cell, device, inputs: dict) -> Launch:
    """Record the variant's passes; `run` replays them (enqueue-only on CUDA)."""
    side = cell.p["size"]
    require_host_memory(cell, device)
    gx, gy = _group(cell, device)
    block_dim = device.effective_block_dim(gx * gy)
    weights = _weights_arg(cell, device, inputs["weights"])
    kernels = _kernels(cell, inputs["weights"], gx, gy)
    if cell.variant == "image":
        src: Any = TextureInput(device, inputs["image"], cell.p["host_memory"])
    else:
        src = device.input_buffer(inputs["image"], cell.p["host_memory"])
    out = device.empty((side, side), np.float32)
    device.fill(out, np.nan)  # poisoned: a pass that writes nothing fails the check
    if cell.variant == "separable-local":
        run = _local_passes(cell, device, kernels, src, out, weights, gx, gy)
    else:
        run = _simt_passes(cell, device, kernels, src, out, weights, gx * gy)

    def end_to_end() -> None:
        src.upload()
        run()
        device.download(out, (side, side), np.float32)

    shared = _shared_bytes(cell, gx, gy)
    return Launch(
        run=run,
        outputs=lambda: {"image": device.download(out, (side, side), np.float32)},
        end_to_end=end_to_end,
        own_traffic=_own_traffic(cell, gx, gy),
        occupancy=occupancy.describe(device.info, gx * gy, None, shared, block_dim=block_dim,
                                     shared_bytes_source="estimate"),
        launch_shape=_launch_shape(cell, gx, gy, block_dim),
    )


def _group(cell: Cell, device) -> tuple[int, int]:
    """The group axis: checked against CUDA's limits; on the CPU any shape runs (one thread)."""
    info = device.info
    if info.kind == "cpu":
        return parse_group(cell.p["group"])
    gx, gy = group_shape(cell, info.max_work_group_size, info.max_work_item_sizes)
    if cell.variant == "separable-local":
        require_local_memory(cell, gx, gy, info.local_mem_bytes)
    return gx, gy


def _kernels(cell: Cell, weights: np.ndarray, gx: int, gy: int) -> list[Any]:
    """The variant's kernels from the factory keyed by its compile-time constants."""
    from kernels.blur import blur_warp

    r, mode = cell.p["radius"], cell.p["weights"]
    # float(np.float32) is exact, so the baked constants equal the buffer bit for bit
    baked = tuple(float(w) for w in weights.astype(np.float32)) if mode == "compile-time" else None
    if cell.variant == "separable-local":
        table = blur_warp.tile_kernels(r, mode, baked, gx, gy)
    else:
        table = blur_warp.simt_kernels(r, mode, baked)
    return [table[name] for name in PASSES[cell.variant]]


def _weights_arg(cell: Cell, device, weights: np.ndarray) -> Any:
    """"constant": the weights by value in the kernel's parameter space (Warp has no constant
    memory space; see blur_warp); otherwise a device array ("compile-time" leaves it unused)."""
    if cell.p["weights"] == "constant":
        from kernels.blur import blur_warp

        return blur_warp.weights_type(cell.p["radius"])(*[float(w) for w in weights])
    return device.input_buffer(weights.astype(np.float32), "copy").arg


def _simt_passes(cell: Cell, device, kernels: list[Any], src, out, weights,
                 block_dim: int) -> Callable[[], None]:
    """direct-2d (one pass), separable-global and image (row pass, then column pass)."""
    side = cell.p["size"]
    dims = [side, side]
    if len(kernels) == 1:
        commands = [device.launch(kernels[0], dims, [src.arg, out, weights, side, side], block_dim)]
        return _replay(commands)
    middle = device.empty((side, side), np.float32)
    device.fill(middle, np.nan)
    if cell.variant != "image":
        commands = [device.launch(kernels[0], dims, [src.arg, middle, weights, side, side], block_dim),
                    device.launch(kernels[1], dims, [middle, out, weights, side, side], block_dim)]
        return _replay(commands)
    # A Warp kernel cannot write a texture: the row pass writes an array that is copied into
    # the texture the column pass samples (one extra device-side copy, counted in own_traffic).
    texture = _texture(device, np.full((side, side), np.nan, np.float32))
    rows = device.launch(kernels[0], dims, [src.arg, middle, weights, side, side], block_dim)
    columns = device.launch(kernels[1], dims, [texture, out, weights, side, side], block_dim)

    def run() -> None:
        rows.launch()
        texture.copy_from(middle)
        columns.launch()

    return run


def _local_passes(cell: Cell, device, kernels: list[Any], src, out, weights, gx: int,
                  gy: int) -> Callable[[], None]:
    """separable-local: tile launches over (groups_y, groups_x), each gathering its apron
    through a table of clamped indices (built once here, the same for every iteration)."""
    side, r = cell.p["size"], cell.p["radius"]
    bx, by = grid(cell, gx, gy)
    middle = device.empty((side, side), np.float32)
    device.fill(middle, np.nan)
    columns = device.input_buffer(_clamped(bx * gx, r, side), "copy")
    rows = device.input_buffer(_clamped(by * gy, r, side), "copy")
    dims, block_dim = [by, bx], gx * gy
    commands = [
        device.launch(kernels[0], dims, [src.arg, middle, weights, columns.arg, side, side],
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


def _texture(device, data: np.ndarray) -> Any:
    """A float32 Texture2D sampled like CLK_ADDRESS_CLAMP_TO_EDGE | CLK_FILTER_NEAREST with
    unnormalised coordinates (texel centres at i + 0.5)."""
    wp = device.wp
    return wp.Texture2D(data, filter_mode=wp.TextureFilterMode.CLOSEST,
                        address_mode=wp.TextureAddressMode.CLAMP, normalized_coords=False,
                        device=device.dev)


class TextureInput:
    """The source image as a Texture2D, uploaded by copy_from (the only host strategy a texture
    has: neither a NumPy array nor a pinned buffer can back one)."""

    def __init__(self, device, host: np.ndarray, strategy: str):
        if strategy != "copy":
            raise Skip(f"host_memory={strategy}: the image variant uploads into a Texture2D (copy only)")
        self.device, self.host = device, np.ascontiguousarray(host, dtype=np.float32)
        self.arg = _texture(device, self.host)
        # a non-owning wp.array over the NumPy data: the copy source, built once
        self._source = device.wp.array(self.host, device="cpu", copy=False)
        device.synchronize()

    def upload(self) -> None:
        self.arg.copy_from(self._source)


def _own_traffic(cell: Cell, gx: int, gy: int) -> Traffic:
    """own_traffic() of the spec plus what this implementation adds: the index tables the
    local tiles gather through, and the image variant's copy of the intermediate into a texture."""
    base = own_traffic(cell)
    pixels = cell.p["size"] ** 2
    if cell.variant == "image":
        return Traffic(base.bytes_read + 4 * pixels, base.bytes_written + 4 * pixels, base.flops, base.kind)
    if cell.variant == "separable-local":
        bx, by = grid(cell, gx, gy)
        r = cell.p["radius"]
        indices = 4 * bx * by * ((gx + 2 * r) + (gy + 2 * r))
        return Traffic(base.bytes_read + indices, base.bytes_written, base.flops, base.kind)
    return base


def _shared_bytes(cell: Cell, gx: int, gy: int) -> int:
    """Estimate (Warp reports no per-kernel resources): the larger tile plus its index tile."""
    if cell.variant != "separable-local":
        return 0
    r = cell.p["radius"]
    return local_tile_bytes(cell, gx, gy) + 4 * max(gx, gy) + 8 * r


def _launch_shape(cell: Cell, gx: int, gy: int, block_dim: int) -> dict[str, Any]:
    side = cell.p["size"]
    shape: dict[str, Any] = {"group": [gx, gy], "block_dim": block_dim,
                             "serial_chain": serial_chain(cell)}
    if cell.variant == "separable-local":
        bx, by = grid(cell, gx, gy)
        shape.update(tiles=[by, bx], apron="gathered through clamped index tables (tile_load_indexed)")
    else:
        shape.update(dim=[side, side], block="gx*gy consecutive threads of a row (Warp flattens 2-D launches)")
    if cell.variant == "image":
        shape["intermediate"] = "row pass writes an array, copied into a Texture2D for the column pass"
    return shape


IMPLEMENTATIONS = {name: setup for name in PASSES}
UNSUPPORTED: dict[str, str] = {}
