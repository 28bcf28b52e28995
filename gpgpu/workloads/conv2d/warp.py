"""conv2d in NVIDIA Warp (kernels/conv2d/conv2d_warp.py), the taps and tap order of conv2d.cl.

Launch geometry: direct and image launch dim = (size, size) threads (y, x); on CUDA block_dim is
gx * gy of the group axis, but Warp flattens a 2-D launch, so a block is gx * gy consecutive
threads of one row, not a gx x gy rectangle (launch_shape says so). local-tile is a tile launch
of (groups_y, groups_x) blocks that really covers gx x gy pixels. On warp:cpu a kernel runs on
one thread (effective block_dim 1), so the group axis only shapes the local tiles there and
every group value is accepted. Warp and the kernels are imported inside setup, so listing this
module's variants works without Warp installed.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from gpgpu.backends import kernelsrc, occupancy
from gpgpu.errors import Skip
from gpgpu.workloads.common import group_shape, parse_group
from gpgpu.workloads.conv2d import mask_side, own_traffic
from gpgpu.workloads.conv2d.geometry import grid, require_local_memory, tile_bytes
from gpgpu.workloads.spec import Cell, Launch

KERNELS = {"direct": "conv2d_direct", "local-tile": "conv2d_local", "image": "conv2d_image"}


def setup(cell: Cell, device, inputs: dict) -> Launch:
    """Record the variant's launch; `run` replays it (enqueue-only on CUDA)."""
    side = cell.p["size"]
    gx, gy = _group(cell, device)
    block_dim = device.effective_block_dim(gx * gy)
    mask = _mask_arg(cell, device, inputs["mask"])
    kernel = _kernel(cell, inputs["mask"], gx, gy)
    if cell.variant == "image":
        src: Any = TextureInput(device, inputs["image"], cell.p["host_memory"])
    else:
        src = device.input_buffer(inputs["image"], cell.p["host_memory"])
    out = device.empty((side, side), np.float32)
    device.fill(out, np.nan)  # poisoned: a kernel that writes nothing fails the check
    args = [src.arg, out, mask, side, side]
    if cell.variant == "local-tile":
        bx, by = grid(cell, gx, gy)
        command = device.launch(kernel, [by, bx], args, gx * gy, tiled=True)
    else:
        command = device.launch(kernel, [side, side], args, gx * gy)

    def end_to_end() -> None:
        src.upload()
        command.launch()
        device.download(out, (side, side), np.float32)

    shared = tile_bytes(cell, gx, gy) if cell.variant == "local-tile" else 0
    return Launch(
        run=command.launch,
        outputs=lambda: {"image": device.download(out, (side, side), np.float32)},
        end_to_end=end_to_end,
        own_traffic=own_traffic(cell, gx, gy),
        occupancy=occupancy.describe(device.info, gx * gy, None, shared, block_dim=block_dim,
                                     shared_bytes_source="estimate"),
        launch_shape=_launch_shape(cell, gx, gy, block_dim),
    )


def _group(cell: Cell, device) -> tuple[int, int]:
    """The group axis: checked against CUDA's limits (on the CPU any shape runs, one thread),
    and for local-tile against the image: the shifted window must fit inside it."""
    info = device.info
    if info.kind == "cpu":
        gx, gy = parse_group(cell.p["group"])
    else:
        gx, gy = group_shape(cell.p["group"], info.max_work_group_size, info.max_work_item_sizes)
        if cell.variant == "local-tile":
            require_local_memory(cell, gx, gy, info.local_mem_bytes)
    r, side = mask_side(cell) // 2, cell.p["size"]
    if cell.variant == "local-tile" and (gx + 2 * r > side or gy + 2 * r > side):
        raise Skip(f"local-tile in Warp loads a (gx + 2r) x (gy + 2r) = {gx + 2 * r} x {gy + 2 * r} window "
                   f"shifted inside the image (tile_load cannot clamp); it does not fit in {side} x {side}")
    return gx, gy


def _kernel(cell: Cell, mask: np.ndarray, gx: int, gy: int) -> Any:
    """The variant's kernel from the factory keyed by its compile-time constants."""
    conv2d_warp = kernelsrc.warp_module("conv2d/conv2d_warp.py")

    r, mode = mask_side(cell) // 2, cell.p["mask_memory"]
    # float(np.float32) is exact, so the baked constants equal the buffer bit for bit
    baked = tuple(float(m) for m in mask.astype(np.float32).reshape(-1)) if mode == "compile-time" else None
    if cell.variant == "local-tile":
        return conv2d_warp.tile_kernels(r, mode, baked, gx, gy)[KERNELS[cell.variant]]
    return conv2d_warp.simt_kernels(r, mode, baked)[KERNELS[cell.variant]]


def _mask_arg(cell: Cell, device, mask: np.ndarray) -> Any:
    """"constant": the mask by value in the kernel's parameter space (Warp has no constant
    memory space; see conv2d_warp); otherwise a flat device array ("compile-time" leaves it unread)."""
    flat = mask.astype(np.float32).reshape(-1)
    if cell.p["mask_memory"] == "constant":
        conv2d_warp = kernelsrc.warp_module("conv2d/conv2d_warp.py")

        return conv2d_warp.mask_type(mask_side(cell) // 2)(*[float(m) for m in flat])
    return device.input_buffer(flat, "copy").arg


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


def _launch_shape(cell: Cell, gx: int, gy: int, block_dim: int) -> dict[str, Any]:
    shape: dict[str, Any] = {"group": [gx, gy], "block_dim": block_dim}
    if cell.variant == "local-tile":
        bx, by = grid(cell, gx, gy)
        shape.update(tiles=[by, bx], window="tile + apron shifted inside the image at its edges "
                                             "(tile_load cannot clamp); taps clamp into the window")
    else:
        side = cell.p["size"]
        shape.update(dim=[side, side], block="gx*gy consecutive threads of a row (Warp flattens 2-D launches)")
    return shape


IMPLEMENTATIONS: dict[str, Callable] = {variant: setup for variant in KERNELS}
UNSUPPORTED: dict[str, str] = {}
