"""The plan every language shares: the parameter block (the kernels' copy of the model: one struct
of 4-byte fields, OpenCL constant memory / a GLSL std140 uniform block / a Warp struct), the
launch shape, the state's float4 packing and each variant's own traffic model."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gpgpu.errors import Skip
from gpgpu.workloads import shared as uniform_grid
from gpgpu.workloads.spec import Cell, Traffic
from gpgpu.workloads.sph import model as sph_model
from gpgpu.workloads.sph.model import Model

PARAM_FIELDS = (
    ("n", np.uint32), ("gx", np.int32), ("gy", np.int32), ("gz", np.int32),
    ("reach", np.int32), ("walls", np.uint32), ("write_counts", np.uint32), ("capacity", np.uint32),
    ("h", np.float32), ("h2", np.float32), ("c6", np.float32), ("cs", np.float32),
    ("cv", np.float32), ("k", np.float32), ("rho0", np.float32), ("dt", np.float32),
    ("inv_cell", np.float32), ("grav_x", np.float32), ("grav_y", np.float32), ("grav_z", np.float32),
    ("lo_x", np.float32), ("lo_y", np.float32), ("lo_z", np.float32), ("hi_x", np.float32),
    ("hi_y", np.float32), ("hi_z", np.float32), ("e", np.float32), ("morton", np.uint32),
    ("mask_x", np.uint32), ("mask_y", np.uint32), ("mask_z", np.uint32), ("pad0", np.uint32),
)
PARAM_DTYPE = np.dtype(list(PARAM_FIELDS))
MAX_CELLS = 2**27  # more cells than this (the h/2 grid of a large warp-example box) is a skip
RADIX_BITS = 4  # grid-radix's digit width (OpenCL, GLSL): 16 private counters per work-item
RADIX_ITEMS = 16  # keys per work-item's chunk


def radix_passes(cells: int) -> int:
    """grid-radix's LSD passes: one per RADIX_BITS-bit digit of the largest cell id."""
    return max(1, -(-max(1, (cells - 1).bit_length()) // RADIX_BITS))


def radix_chunks(n: int) -> int:
    return max(1, -(-n // RADIX_ITEMS))


def param_values(model: Model, capacity: int = 0, write_counts: bool = False) -> dict[str, float | int]:
    gx, gy, gz = model.dims
    g, lo, hi = model.gravity, model.lo, model.hi
    masks = model.morton_masks
    return {"n": model.n, "gx": gx, "gy": gy, "gz": gz, "reach": model.reach, "walls": int(model.walls),
            "write_counts": int(write_counts), "capacity": capacity,
            "h": model.h, "h2": model.h2, "c6": model.c6, "cs": model.cs, "cv": model.cv, "k": model.k,
            "rho0": model.rho0, "dt": model.dt, "inv_cell": model.inv_cell,
            "grav_x": g[0], "grav_y": g[1], "grav_z": g[2], "lo_x": lo[0], "lo_y": lo[1], "lo_z": lo[2],
            "hi_x": hi[0], "hi_y": hi[1], "hi_z": hi[2], "e": model.restitution,
            "morton": int(model.cell_order == "morton"), "mask_x": masks[0], "mask_y": masks[1], "mask_z": masks[2],
            "pad0": 0}


def param_block(model: Model, capacity: int = 0, write_counts: bool = False) -> np.ndarray:
    block = np.zeros(1, PARAM_DTYPE)
    for name, value in param_values(model, capacity, write_counts).items():
        block[name] = value
    return block


@dataclass(frozen=True)
class Plan:
    variant: str
    model: Model
    local_size: int
    capacity: int = 32
    reorder: bool = True
    write_counts: bool = False

    @property
    def n(self) -> int:
        return self.model.n

    @property
    def groups(self) -> int:
        return max(1, -(-self.n // self.local_size))

    def launch_shape(self) -> dict:
        shape = {"local_size": self.local_size, "groups": self.groups, "scene": self.model.scene.name}
        if self.variant != "brute-force":
            shape.update(cell_size=self.model.cell, dims=list(self.model.dims), searched=self.model.searched)
        if self.variant in ("grid-counting", "grid-radix"):
            shape.update(reorder=self.reorder, cell_order=self.model.cell_order, cells=self.model.cells)
        if self.variant == "grid-counting":
            shape["scan_levels"] = list(uniform_grid.scan_levels(self.model.cells))
        if self.variant == "atomic-buckets":
            shape["capacity"] = self.capacity
        return shape


def plan(cell: Cell, model: Model | None = None, write_counts: bool = False) -> Plan:
    p = cell.p
    model = model or sph_model.model_for(p)
    pl = Plan(cell.variant, model, int(p.get("local_size", 64)), int(p.get("capacity", 32)),
              str(p.get("reorder", "yes")) == "yes", write_counts)
    if cell.variant != "brute-force" and model.cells > MAX_CELLS:
        raise Skip(f"cell_size={model.cell} makes {model.cells} grid cells over the {model.scene.name} box "
                   f"(more than {MAX_CELLS})")
    return pl


def pack(a: np.ndarray, w: np.ndarray | None = None) -> np.ndarray:
    """(n, 3) -> (max(n, 1), 4) float32, w = 0 (or `w`)."""
    n = len(a)
    out = np.zeros((max(n, 1), 4), np.float32)
    out[:n, :3] = a
    if w is not None:
        out[:n, 3] = w
    return out


def own_traffic(pl: Plan) -> Traffic:
    """Bytes the variant moves: each pass reads its candidates' float4 state (density: x; force: x
    with rho, and v), at the lattice's candidate count per particle; the grid build; the state."""
    n, m = pl.n, pl.model
    state = 2 * 16 * n
    if pl.variant == "brute-force":
        cand = n  # every particle, from local memory: the global reads are the tiles
        reads = state + 3 * 16 * n * pl.groups
    else:
        spacing = m.layout.spacing
        cand = max(1.0, ((2 * m.reach + 1) * m.cell_size / spacing) ** 3)
        reads = state + int(n * cand * (16 + 32))
        if pl.variant == "grid-counting":
            reads += uniform_grid.build_bytes(n, m.cells) + (2 * 32 * n if pl.reorder else 0)
        elif pl.variant == "grid-radix":  # per pass: keys read twice, pairs written; histograms; the search
            digits = 1 << RADIX_BITS
            reads += radix_passes(m.cells) * (4 * n * 3 + 8 * n + 4 * digits * 3 * radix_chunks(n)) \
                + 4 * m.cells * 16 \
                + (2 * 32 * n if pl.reorder else 0)
        else:
            reads += 4 * m.cells + 8 * n + int(4 * n * cand)
    flops = int(n * cand * 60)
    return Traffic(bytes_read=int(reads), bytes_written=2 * 16 * n + 16 * n, flops=flops, kind="copy")


def require_fits(nbytes: int, limit: int | None, what: str) -> None:
    if limit is not None and nbytes > limit:
        raise Skip(f"{what} needs {nbytes / 2**20:.4g} MiB in one buffer; the device allows {limit / 2**20:.4g} MiB")


def cell_coords(x: np.ndarray, model: Model) -> np.ndarray:
    """The float32 cell coordinates the kernels compute: clamp((x - lo) / cell, 0, G - 1), truncated."""
    q = np.maximum((np.asarray(x, np.float32) - np.array(model.lo, np.float32)) * np.float32(model.inv_cell),
                   np.float32(0))
    return np.minimum(q, np.array(model.dims, np.float32) - 1).astype(np.int64)


def deposit_bits(v: np.ndarray, mask: int) -> np.ndarray:
    """Bit k of v to the k-th lowest set bit of mask: one axis of a Morton id."""
    out = np.zeros_like(v)
    k = 0
    for position in range(mask.bit_length()):
        if mask >> position & 1:
            out |= ((v >> k) & 1) << position
            k += 1
    return out


def cell_ids(coords: np.ndarray, model: Model) -> np.ndarray:
    """The kernels' linear cell ids of integer cell coordinates (n, 3), in the model's cell order."""
    if model.cell_order == "morton":
        return sum(deposit_bits(coords[:, axis], mask) for axis, mask in enumerate(model.morton_masks))
    gx, gy, _ = model.dims
    return (coords[:, 2] * gy + coords[:, 1]) * gx + coords[:, 0]


def max_candidates(x: np.ndarray, model: Model) -> tuple[int, int]:
    """(most particles in one cell, most candidates over one particle's searched cells) for
    positions x: the GLSL loop lengths of a grid gather, over the occupied cells only."""
    if not len(x):
        return 0, 0
    coords = cell_coords(x, model)
    ids = cell_ids(coords, model)
    cells, first, counts = np.unique(ids, return_index=True, return_counts=True)
    at = coords[first]
    dims = np.array(model.dims)
    total = np.zeros(len(cells), np.int64)
    r = model.reach
    for dz in range(-r, r + 1):
        for dy in range(-r, r + 1):
            for dx in range(-r, r + 1):
                c = at + np.array([dx, dy, dz])
                inside = ((c >= 0) & (c < dims)).all(axis=1)
                other = cell_ids(np.clip(c, 0, dims - 1), model)
                k = np.minimum(np.searchsorted(cells, other), len(cells) - 1)
                total += np.where(inside & (cells[k] == other), counts[k], 0)
    return int(counts.max()), int(total.max())
