"""What every particles implementation shares, so the three languages do the same work: the
parameter block the kernels read (the CUDA sample's __constant__ SimParams: one layout for the
OpenCL struct, the GLSL uniform block and the Warp struct), the launch plan, the counting sort's
scan levels, each variant's own traffic and the loop lengths a GLSL shader runs."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from gpgpu.errors import Skip
from gpgpu.workloads import shared as uniform_grid
from gpgpu.workloads.particles import model as particle_model
from gpgpu.workloads.particles.model import Model
from gpgpu.workloads.spec import Cell, Traffic

# The parameter block, every field 4 bytes (no vector members: OpenCL's struct, GLSL's std140
# block and NumPy agree without padding rules). Field order is the kernels' struct order.
PARAM_FIELDS = (
    ("n", np.uint32), ("grid", np.int32), ("capacity", np.uint32), ("write_counts", np.uint32),
    ("walls", np.uint32), ("collider", np.uint32), ("pad0", np.uint32), ("pad1", np.uint32),
    ("dt", np.float32), ("radius", np.float32), ("diam", np.float32), ("diam2", np.float32),
    ("inv_diam", np.float32), ("half_g", np.float32), ("limit", np.float32), ("drag", np.float32),
    ("spring", np.float32), ("damping", np.float32), ("shear", np.float32), ("restitution", np.float32),
    ("col_r", np.float32), ("pad2", np.float32), ("pad3", np.float32), ("pad4", np.float32),
    ("gx", np.float32), ("gy", np.float32), ("gz", np.float32),
    ("wx", np.float32), ("wy", np.float32), ("wz", np.float32),
    ("cx", np.float32), ("cy", np.float32), ("cz", np.float32),
)
PARAM_DTYPE = np.dtype(list(PARAM_FIELDS))

# the counting sort's scan shape: the shared grid build's (gpgpu/workloads/shared)
SCAN_LOCAL, SCAN_ITEMS, SCAN_BLOCK = uniform_grid.SCAN_LOCAL, uniform_grid.SCAN_ITEMS, uniform_grid.SCAN_BLOCK
NEIGHBOUR_CELLS = 27
ROWS = 9  # the 27 cells as (dz, dy) rows of three contiguous cells in sorted order


def param_values(model: Model, capacity: int = 0, write_counts: bool = False) -> dict[str, float | int]:
    """The parameter block's values (the kernels' copy of the model)."""
    g, w, c = model.gravity, model.wind, model.centre
    return {
        "n": model.n, "grid": model.grid, "capacity": capacity, "write_counts": int(write_counts),
        "walls": int(model.constants.walls), "collider": int(model.has_collider),
        "pad0": 0, "pad1": 0,
        "dt": model.dt, "radius": model.radius, "diam": model.diam, "diam2": model.diam2,
        "inv_diam": model.inv_diam, "half_g": model.half_g, "limit": model.limit, "drag": model.drag,
        "spring": model.spring, "damping": model.damping, "shear": model.shear,
        "restitution": model.restitution, "col_r": model.col_r, "pad2": 0.0, "pad3": 0.0, "pad4": 0.0,
        "gx": g[0], "gy": g[1], "gz": g[2], "wx": w[0], "wy": w[1], "wz": w[2],
        "cx": c[0], "cy": c[1], "cz": c[2],
    }


def param_block(model: Model, capacity: int = 0, write_counts: bool = False) -> np.ndarray:
    """The parameter block as bytes-compatible NumPy (one record)."""
    block = np.zeros(1, PARAM_DTYPE)
    for name, value in param_values(model, capacity, write_counts).items():
        block[name] = value
    return block


@dataclass(frozen=True)
class Plan:
    variant: str
    model: Model
    soa: bool
    local_size: int
    capacity: int
    reorder: bool
    write_counts: bool = False

    @property
    def n(self) -> int:
        return self.model.n

    @property
    def groups(self) -> int:
        return math.ceil(self.n / self.local_size)

    @property
    def global_size(self) -> int:
        return self.groups * self.local_size

    @property
    def scan_levels(self) -> tuple[int, ...]:
        """Values scanned at each level of the counting sort's exclusive scan: the G^3 counts plus
        one (its last offset is n), then each level's block sums, down to one block."""
        return uniform_grid.scan_levels(self.model.cells)

    def launch_shape(self) -> dict:
        shape = {"local_size": self.local_size, "groups": self.groups, "layout": "soa" if self.soa else "aos",
                 "grid": self.model.grid, "cells": self.model.cells, "radius": self.model.radius}
        if self.variant == "atomic-cells":
            shape["capacity"] = self.capacity
        if self.variant == "sorted-grid":
            shape.update(reorder=self.reorder, scan_levels=list(self.scan_levels), scan_block=SCAN_BLOCK)
        return shape


def plan(cell: Cell, model: Model | None = None, write_counts: bool = False) -> Plan:
    p = cell.p
    model = model or particle_model.model_for(p)
    return Plan(cell.variant, model, p.get("layout", "aos") == "soa", int(p.get("local_size", 128)),
                int(p.get("capacity", 16)), p.get("reorder", "yes") == "yes", write_counts)


def state_bytes(pl: Plan) -> int:
    """Bytes of one particle's position + velocity as stored."""
    return 24 if pl.soa else 32


def lattice_occupancy(model: Model) -> float:
    """Mean particles per cell inside the initial lattice: (cell / spacing) per axis, multiplied."""
    cell, r = 2.0 / model.grid, model.radius
    return (cell / (particle_model.SPACING_XZ * r)) ** 2 * (cell / (particle_model.SPACING_Y * r))


def own_traffic(pl: Plan) -> Traffic:
    """Bytes the variant moves per step (a model: neighbour candidates from the initial lattice's
    density, caches ignored)."""
    n, s, cells = pl.n, state_bytes(pl), pl.model.cells
    pos = 12 if pl.soa else 16
    candidates = min(n, NEIGHBOUR_CELLS * lattice_occupancy(pl.model))
    read, written = s * n, s * n  # the particle's own state, its result
    if pl.variant == "brute-force":
        read += pl.groups * n * s  # every work-group stages every particle
    elif pl.variant == "atomic-cells":
        written += 4 * cells + 4 * n  # counters cleared; slots written
        read += pos * n + 8 * n  # cell ids; atomic read-modify-write
        read += n * (NEIGHBOUR_CELLS * 4 + candidates * (4 + s))  # counters, slots, neighbours
    else:
        scan = 4 * sum(pl.scan_levels)
        written += 4 * (cells + 1) + 8 * n + 2 * scan + 4 * n + 4 * n  # clear, cell/slot, scan, scatter, rank
        read += pos * n + 8 * n + 3 * scan + 12 * n + 8 * n + 4 * n * max(1.0, lattice_occupancy(pl.model))
        if pl.reorder:
            read += 4 * n + s * n
            written += s * n
        read += n * (ROWS * 8 + candidates * (s + (0 if pl.reorder else 4)))
    return Traffic(int(read), int(written), kind="copy")


def max_candidates(x: np.ndarray, model: Model) -> tuple[int, int]:
    """(most particles in one cell, most candidates over one particle's 27 cells) for positions x
    (the GLSL loop lengths of a grid gather), from the float32 cells the kernels compute; over
    the occupied cells only (a sparse walk: G^3 reaches 2^24 at N = 2^20)."""
    if not len(x):
        return 0, 0
    coords = particle_model.cell_coords(np.asarray(x, np.float32), model)
    g = model.grid
    ids = particle_model.cell_ids(coords, g)
    cells, first, counts = np.unique(ids, return_index=True, return_counts=True)
    at = coords[first]
    total = np.zeros(len(cells), np.int64)
    for dz in (-1, 0, 1):
        for dy in (-1, 0, 1):
            for dx in (-1, 0, 1):
                c = at + np.array([dx, dy, dz])
                inside = ((c >= 0) & (c < g)).all(axis=1)
                other = particle_model.cell_ids(np.clip(c, 0, g - 1), g)
                k = np.searchsorted(cells, other)
                k = np.minimum(k, len(cells) - 1)
                total += np.where(inside & (cells[k] == other), counts[k], 0)
    return int(counts.max()), int(total.max())


def pack_state(a: np.ndarray, soa: bool) -> np.ndarray:
    """(n, 3) float32 as stored: (n, 4) with w = 0 (aos) or three planes of n floats (soa)."""
    a = np.asarray(a, np.float32).reshape(-1, 3)
    if soa:
        return np.ascontiguousarray(a.T).reshape(-1)
    out = np.zeros((len(a), 4), np.float32)
    out[:, :3] = a
    return out


def unpack_state(stored: np.ndarray, n: int, soa: bool) -> np.ndarray:
    """The stored layout back to (n, 3) float32."""
    stored = np.asarray(stored, np.float32)
    if soa:
        return np.ascontiguousarray(stored.reshape(3, n).T)
    return np.ascontiguousarray(stored.reshape(n, 4)[:, :3])


def stored_shape(n: int, soa: bool) -> tuple[int, ...]:
    return (3 * n,) if soa else (n, 4)


def cell_list_bytes(pl: Plan) -> int:
    return 4 * pl.model.cells * pl.capacity


def require_fits(nbytes: int, limit: int | None, what: str) -> None:
    """A buffer the device cannot allocate is a skip with the reason."""
    if limit is not None and nbytes > limit:
        raise Skip(f"{what} needs {nbytes / 2**20:.4g} MiB in one buffer; the device allows {limit / 2**20:.4g} MiB")
