"""Launch geometry and defines every conv2d kernel implementation shares."""

from __future__ import annotations

import numpy as np

from gpgpu.errors import Skip
from gpgpu.workloads.common import grid_2d
from gpgpu.workloads.conv2d import mask_side
from gpgpu.workloads.spec import Cell

MASK_MODE = {"constant": 0, "global": 1, "compile-time": 2}


def grid(cell: Cell, gx: int, gy: int) -> tuple[int, int]:
    """Work-groups covering the image, one work-item per output pixel."""
    return grid_2d(cell.p["size"], cell.p["size"], gx, gy)


def tile_bytes(cell: Cell, gx: int, gy: int) -> int:
    """local-tile: the group's tile plus an r-wide apron on all four sides, float32."""
    r = mask_side(cell) // 2
    return 4 * (gx + 2 * r) * (gy + 2 * r)


def require_local_memory(cell: Cell, gx: int, gy: int, limit: int | None) -> int:
    need = tile_bytes(cell, gx, gy)
    if limit is not None and need > limit:
        raise Skip(f"local-tile needs {need} bytes of local memory for group={cell.p['group']} "
                   f"mask={cell.p['mask']}; the device has {limit}")
    return need


def mask_list(mask: np.ndarray) -> str:
    """The float32 mask, row-major, as C / GLSL float literals joined without spaces (one -D option).
    repr of a float32 widened to float round-trips, so the compiled constants equal the buffer."""
    return ",".join(f"{float(m)!r}f" for m in mask.astype(np.float32).reshape(-1))


def defines(cell: Cell, mask: np.ndarray, gx: int, gy: int) -> dict[str, object]:
    """RADIUS, GROUP_X/Y, MASK_MODE and, for compile-time masks, MASK_LIST."""
    out: dict[str, object] = {"RADIUS": mask_side(cell) // 2, "GROUP_X": gx, "GROUP_Y": gy,
                              "MASK_MODE": MASK_MODE[cell.p["mask_memory"]]}
    if cell.p["mask_memory"] == "compile-time":
        out["MASK_LIST"] = mask_list(mask)
    return out
