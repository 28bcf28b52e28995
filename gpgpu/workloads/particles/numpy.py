"""particles baseline: the step in vectorised NumPy float32, written to be fast (the competitor the
kernels are judged against, so an honest one):

- cells in float32, linear ids, a stable argsort by id, the cell offsets by bincount + cumsum;
- positions and velocities gathered into sorted order once (coherent gathers after that);
- candidate pairs over the half neighbourhood, each unordered pair once (the particle's own row
  of three cells after itself, then four rows above whole: model.half_pair_candidates), expanded
  with repeat / arange, filtered by distance;
- each pair's force computed once in float32 and added to i and subtracted from j by bincount
  (F_ji = -F_ij), integration, walls and collider vectorised, results scattered back."""

from __future__ import annotations

import numpy as np

from gpgpu.workloads.particles import model as particle_model
from gpgpu.workloads.particles.model import Model
from gpgpu.workloads.spec import Cell, Launch

F32 = np.float32


def candidates(cx: np.ndarray, cy: np.ndarray, cz: np.ndarray, start: np.ndarray, grid: int):
    """model.half_pair_candidates in int32: pairs (a, b), a < b in sorted order, each unordered
    pair of particles in adjacent cells once (own row after the particle, four rows above whole)."""
    n = len(cx)
    lo_x, hi_x = np.maximum(cx - 1, 0), np.minimum(cx + 1, grid - 1)
    own = np.arange(n, dtype=np.int32)
    row_base = (cz * grid + cy) * grid
    begins, ends = [own + 1], [start[row_base + hi_x + 1]]
    for dz, dy in particle_model.HALF_ROWS:
        y, z = cy + dy, cz + dz
        ok = (y >= 0) & (y < grid) & (z < grid)
        row = np.where(ok, row_base + (dz * grid + dy) * grid, 0)
        b = start[row + lo_x]
        begins.append(b)
        ends.append(np.where(ok, start[row + hi_x + 1], b))
    begin = np.concatenate(begins)
    count = np.concatenate(ends) - begin
    np.maximum(count, 0, out=count)
    first = np.repeat(np.tile(own, len(begins)), count)
    offsets = np.cumsum(count, dtype=np.int32) - count
    second = np.arange(int(count.sum()), dtype=np.int32) - np.repeat(offsets - begin, count)
    return first, second


def step(x: np.ndarray, v: np.ndarray, model: Model) -> tuple[np.ndarray, np.ndarray]:
    """One step of (n, 3) float32 positions and velocities; returns (x', v') float32. Inside, the
    state is three planes (gathers of 1-D arrays are NumPy's fast path)."""
    n, grid = len(x), model.grid
    q = np.floor((x + F32(1)) * F32(model.half_g)).astype(np.int32)
    np.clip(q, 0, grid - 1, out=q)
    ids = (q[:, 2] * grid + q[:, 1]) * grid + q[:, 0]
    order = np.argsort(ids, kind="stable")
    start = np.zeros(model.cells + 1, np.int32)
    np.cumsum(np.bincount(ids, minlength=model.cells), out=start[1:])
    qs = q[order]
    xs, vs = np.ascontiguousarray(x[order].T), np.ascontiguousarray(v[order].T)
    a, b = candidates(qs[:, 0], qs[:, 1], qs[:, 2], start, grid)
    d = [xs[k][b] - xs[k][a] for k in range(3)]
    d2 = d[0] * d[0]
    d2 += d[1] * d[1]
    d2 += d[2] * d[2]
    keep = np.flatnonzero((d2 < F32(model.diam2)) & (d2 > 0))
    force = np.zeros((3, n), F32)
    if keep.size:
        a, b = a[keep], b[keep]
        dist = np.sqrt(d2[keep])
        nrm = [dk[keep] / dist for dk in d]
        vrel = [vs[k][b] - vs[k][a] for k in range(3)]
        vn = vrel[0] * nrm[0] + vrel[1] * nrm[1] + vrel[2] * nrm[2]
        delta = F32(model.diam) - dist
        s = delta * F32(model.inv_diam)
        sd, st, sp = s * F32(model.damping), s * F32(model.shear), F32(model.spring) * delta
        for k in range(3):
            f = sd * vrel[k] + st * (vrel[k] - vn * nrm[k]) - sp * nrm[k]
            force[k] = np.bincount(a, f, minlength=n) - np.bincount(b, f, minlength=n)
    g, w = np.array(model.gravity, F32)[:, None], np.array(model.wind, F32)[:, None]
    v1 = vs + F32(model.dt) * (g + F32(model.drag) * (w - vs) + force)
    x1 = xs + F32(model.dt) * v1
    e = F32(model.restitution)
    if model.constants.walls:
        lim = F32(model.limit)
        hit = np.abs(x1) > lim
        np.clip(x1, -lim, lim, out=x1)
        v1[hit] *= -e
    if model.has_collider:
        c, col_r = np.array(model.centre, F32)[:, None], F32(model.col_r)
        dc = x1 - c
        dist = np.sqrt(dc[0] * dc[0] + dc[1] * dc[1] + dc[2] * dc[2])
        at = np.flatnonzero((dist < col_r) & (dist > 0))
        if at.size:
            nrm = dc[:, at] / dist[at]
            x1[:, at] = c + nrm * col_r
            vn = np.einsum("ij,ij->j", v1[:, at], nrm)
            inward = vn < 0
            v1[:, at[inward]] -= ((F32(1) + e) * vn[inward]) * nrm[:, inward]
    out_x, out_v = np.empty((n, 3), F32), np.empty((n, 3), F32)
    out_x[order], out_v[order] = x1.T, v1.T
    return out_x, out_v


def setup(cell: Cell, device, inputs: dict) -> Launch:
    model = particle_model.model_for(cell.p)
    x, v = np.ascontiguousarray(inputs["x"], F32), np.ascontiguousarray(inputs["v"], F32)
    result: dict[str, np.ndarray] = {}

    def run() -> None:
        result["x"], result["v"] = step(x, v, model)

    return Launch(run=run, outputs=lambda: {"x": result["x"].copy(), "v": result["v"].copy(),
                                            "overflow": np.zeros(1, np.uint32)},
                  launch_shape={"call": "numpy float32: argsort by cell, half-neighbourhood pairs, bincount"})


IMPLEMENTATIONS = {"library": setup}
