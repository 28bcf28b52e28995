"""sph baseline: the step in NumPy float32 by brute force, the competitor of the PoCL bar. The
neighbour search is the O(N^2) part: distances of a chunk of rows against every particle (planes
of x, y, z: NumPy's fast path), pairs within h kept by flatnonzero; then the density, pressure and
viscosity terms are computed once per kept pair and summed per particle by bincount, so beyond the
search the work is proportional to the pairs (an honest, vectorised competitor)."""

from __future__ import annotations

import numpy as np

from gpgpu.workloads.spec import Cell, Launch
from gpgpu.workloads.sph import model as sph_model
from gpgpu.workloads.sph.model import Model

F32 = np.float32
CHUNK_ELEMENTS = 2**22  # rows x n distances per chunk (16 MiB per float32 plane)


def brute_pairs(xs: list[np.ndarray], h2: float) -> tuple[np.ndarray, np.ndarray]:
    """Ordered pairs (i, j) with d2 < h2 in float32, i itself included (d2 = 0)."""
    n = len(xs[0])
    rows = max(1, CHUNK_ELEMENTS // max(n, 1))
    first, second = [], []
    for b in range(0, n, rows):
        e = min(n, b + rows)
        d2 = np.square(xs[0][None, :] - xs[0][b:e, None])
        d2 += np.square(xs[1][None, :] - xs[1][b:e, None])
        d2 += np.square(xs[2][None, :] - xs[2][b:e, None])
        flat = np.flatnonzero(d2 < F32(h2))
        first.append((flat // n + b).astype(np.int32))
        second.append((flat % n).astype(np.int32))
    return np.concatenate(first), np.concatenate(second)


def step(x: np.ndarray, v: np.ndarray, model: Model) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One step of (n, 3) float32 positions and velocities: (x', v', rho) float32."""
    n = len(x)
    xs, vs = [np.ascontiguousarray(x[:, c]) for c in range(3)], [np.ascontiguousarray(v[:, c]) for c in range(3)]
    i, j = brute_pairs(xs, model.h2)
    d = [xs[c][j] - xs[c][i] for c in range(3)]
    d2 = d[0] * d[0] + d[1] * d[1] + d[2] * d[2]
    q = F32(model.h2) - d2
    rho = (F32(model.c6) * np.bincount(i, q * q * q, minlength=n)).astype(F32)
    p = F32(model.k) * (rho - F32(model.rho0))
    keep = np.flatnonzero(d2 > 0)
    i, j, d2 = i[keep], j[keep], d2[keep]
    r = np.sqrt(d2)
    hr = F32(model.h) - r
    s = (p[i] + p[j]) / (F32(2) * rho[j]) * (hr * hr / r)
    w = hr / rho[j]
    x1, v1 = np.empty((n, 3), F32), np.empty((n, 3), F32)
    for c in range(3):
        fp = np.bincount(i, s * d[c][keep], minlength=n)
        fv = np.bincount(i, w * (vs[c][j] - vs[c][i]), minlength=n)
        a = ((F32(model.cv) * fv - F32(model.cs) * fp) / rho + F32(model.gravity[c])).astype(F32)
        v1[:, c] = vs[c] + F32(model.dt) * a
        x1[:, c] = xs[c] + F32(model.dt) * v1[:, c]
    if model.walls:
        lo, hi, e = np.array(model.lo, F32), np.array(model.hi, F32), F32(model.restitution)
        out = (x1 < lo) | (x1 > hi)
        np.clip(x1, lo, hi, out=x1)
        v1[out] *= -e
    return x1, v1, rho


def setup(cell: Cell, device, inputs: dict) -> Launch:
    model = sph_model.model_for(cell.p)
    x, v = np.ascontiguousarray(inputs["x"], F32), np.ascontiguousarray(inputs["v"], F32)
    result: dict[str, np.ndarray] = {}

    def run() -> None:
        result["x"], result["v"], result["rho"] = step(x, v, model)

    return Launch(run=run, outputs=lambda: {k: a.copy() for k, a in result.items()},
                  launch_shape={"call": "numpy float32 brute force: chunked all-pairs distances, pair terms by "
                                        "bincount"})


IMPLEMENTATIONS = {"library": setup}
