"""Launch geometry and defines every blur implementation shares."""

from __future__ import annotations

import numpy as np

from gpgpu.errors import Skip
from gpgpu.workloads.blur import CHANNELS
from gpgpu.workloads.common import grid_2d
from gpgpu.workloads.spec import Cell

WEIGHTS_MODE = {"constant": 0, "global": 1, "compile-time": 2}


def grid(cell: Cell, gx: int, gy: int, items: int = 1) -> tuple[int, int]:
    """Work-groups along x and y covering the image, `items` pixels along x per work-item and,
    for sliding-private, strip_rows rows per work-item along y (edge groups are partly idle)."""
    side = cell.p["size"]
    rows = cell.p["strip_rows"] if "strip_rows" in cell.p else 1
    return grid_2d(side, side, gx, gy, items, rows)


def pixel_bytes(cell: Cell) -> int:
    """Bytes of one pixel in a float local tile (a float, or a float4 for RGBA)."""
    return 4 * CHANNELS[cell.p.get("pixel", "r32f")]


def local_tile_bytes(cell: Cell, gx: int, gy: int) -> int:
    """Local memory the larger of the two separable-local tiles needs."""
    r = cell.p["radius"]
    return pixel_bytes(cell) * max(gy * (gx + 2 * r), (gy + 2 * r) * gx)


def fused_tile_bytes(cell: Cell, gx: int, gy: int) -> int:
    """fused-local: the tile with a four-sided apron plus the row-blurred band."""
    r = cell.p["radius"]
    return pixel_bytes(cell) * ((gy + 2 * r) * (gx + 2 * r) + (gy + 2 * r) * gx)


def require_local_memory(cell: Cell, gx: int, gy: int, limit: int | None) -> int:
    need = fused_tile_bytes(cell, gx, gy) if cell.variant == "fused-local" else local_tile_bytes(cell, gx, gy)
    if limit is not None and need > limit:
        raise Skip(f"{cell.variant} needs {need} bytes of local memory for group={cell.p['group']} "
                   f"radius={cell.p['radius']}; the device has {limit}")
    return need


def defines(cell: Cell, weights: np.ndarray, gx: int, gy: int) -> dict[str, object]:
    out: dict[str, object] = {"RADIUS": cell.p["radius"], "GROUP_X": gx, "GROUP_Y": gy,
                              "WEIGHTS_MODE": WEIGHTS_MODE[cell.p["weights"]]}
    if cell.p["weights"] == "compile-time":
        # repr of a float32 round-trips exactly, so the compiled constants equal the buffer
        out["WEIGHT_LIST"] = ",".join(f"{float(w)!r}f" for w in weights.astype(np.float32))
    return out


def require_pixel(cell: Cell, implemented: tuple[str, ...], where: str) -> str:
    """The cell's pixel storage, or a Skip naming what this implementation offers."""
    pixel = cell.p.get("pixel", "r32f")
    if pixel not in implemented:
        raise Skip(f"pixel={pixel} is not implemented in {where} (implemented: {', '.join(implemented)})")
    return pixel


def items_per_thread(cell: Cell, implemented: tuple[str, ...], where: str) -> int:
    """The cell's items per work-item, or a Skip when this variant writes one pixel per item."""
    items = cell.p.get("items_per_thread", 1)
    if items != 1 and cell.variant not in implemented:
        raise Skip(f"items_per_thread={items}: {where} {cell.variant} writes one pixel per work-item "
                   f"(items per work-item in: {', '.join(implemented) or 'none'})")
    return items
