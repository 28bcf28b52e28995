"""The SPH model in code: scenes (constants), the initial state, the float64 reference step and the
comparison with its stated bounds. Every constant is rounded to float32 once (what the kernels get)
and the reference computes in float64 from those values.

Müller, Charypar, Gross 2003, 3-D, h the support radius, r = |x_i - x_j|, d = x_j - x_i:
    rho_i = m C6 sum_j (h^2 - r^2)^3 over r < h, j = i included      C6 = 315 / (64 pi h^9)
    p_i   = k (rho_i - rho0)                                           (Müller's equation of state)
    f_i^p = -s m CS sum_{j != i, r < h} (p_i + p_j) / (2 rho_j) (h - r)^2 d / r    CS = 45 / (pi h^6)
    f_i^v = mu m CV sum_{j != i, r < h} (v_j - v_i) / rho_j (h - r)                CV = 45 / (pi h^6)
    a_i   = (f_i^p + f_i^v) / rho_i + g
    v' = v + dt a,  x' = x + dt v'  (semi-implicit Euler), then the box: per axis, x' below lo or
    above hi is clamped there and that velocity component multiplied by -e.
s = +1 is Müller's sign (the pressure force pushes apart where p > 0); s = -1 is Warp's
example_sph convention (its pressure_normalization is -45 m / (pi h^6) times a sum over -d / r:
exactly -1 x Müller's f^p; with its rest density far above the lattice's, every pressure is
negative and the two flips make the net force repulsive).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

F32 = np.float32
U = 2.0**-24  # float32 unit roundoff
SCENES = ("dam-break", "warp-example")
CELL_ORDERS = ("row-major", "morton")
WARP_N = 62_500  # example_sph's particles (25 x 100 x 25 on a lattice of spacing h)


def f32(x: float) -> float:
    return float(F32(x))


@dataclass(frozen=True)
class Scene:
    name: str
    h: float
    mass: float
    rho0: float
    k: float
    mu: float
    dt: float
    g: float  # along y
    restitution: float  # e: the wall multiplies the normal velocity by -e
    sign: float  # +1 Müller's pressure force, -1 Warp example_sph's
    source: str


DAM_BREAK = Scene("dam-break", h=0.0457, mass=0.02, rho0=998.29, k=3.0, mu=3.5, dt=0.01 / 4, g=-9.82,
                  restitution=0.5, sign=1.0,
                  source="Kelager 2006 'water' (h 0.0457 m, m 0.02 kg, rho0 998.29, k 3, mu 3.5, g -9.82); "
                         "dt 0.0025 s (his 0.01 s over 4: the column's free-fall speed stays below h / dt)")
WARP_EXAMPLE = Scene("warp-example", h=0.8, mass=0.01 * 0.8**3, rho0=1.0, k=20.0, mu=0.025, dt=0.01 * 0.8,
                     g=-0.1, restitution=0.95, sign=-1.0,
                     source="warp/examples/core/example_sph.py (h 0.8, m 0.01 h^3, rho0 1, k 20, mu 0.025, "
                            "dt 0.01 h, g -0.1, damping -0.95, its pressure sign)")
SCENE = {s.name: s for s in (DAM_BREAK, WARP_EXAMPLE)}


@dataclass(frozen=True)
class Model:
    """A scene at n particles with a cell size (`cell` = "h": 27 cells searched, "h/2": 125) and a
    linear order of the grid's cells (`cell_order`: "row-major" (z G_y + y) G_x + x, or "morton":
    the bits of x, y and z interleaved, each axis with the bits its cell count needs: see
    morton_masks)."""

    n: int
    scene: Scene = DAM_BREAK
    cell: str = "h"
    walls: bool = True
    gravity_on: bool = True
    cell_order: str = "row-major"

    # float32-rounded constants (what the kernels get)
    @cached_property
    def h(self) -> float:
        return f32(self.scene.h)

    @cached_property
    def h2(self) -> float:
        return f32(self.h * self.h)

    @cached_property
    def c6(self) -> float:
        return f32(315.0 * self.scene.mass / (64.0 * math.pi * self.scene.h**9))

    @cached_property
    def cs(self) -> float:
        return f32(self.scene.sign * 45.0 * self.scene.mass / (math.pi * self.scene.h**6))

    @cached_property
    def cv(self) -> float:
        return f32(45.0 * self.scene.mu * self.scene.mass / (math.pi * self.scene.h**6))

    @cached_property
    def k(self) -> float:
        return f32(self.scene.k)

    @cached_property
    def rho0(self) -> float:
        return f32(self.scene.rho0)

    @cached_property
    def dt(self) -> float:
        return f32(self.scene.dt)

    @cached_property
    def gravity(self) -> tuple[float, float, float]:
        return (0.0, f32(self.scene.g) if self.gravity_on else 0.0, 0.0)

    @cached_property
    def restitution(self) -> float:
        return f32(self.scene.restitution)

    @property
    def reach(self) -> int:
        """Cells searched either side of a particle's own per axis."""
        return 1 if self.cell == "h" else 2

    @property
    def searched(self) -> int:
        return (2 * self.reach + 1) ** 3

    @cached_property
    def cell_size(self) -> float:
        return f32(self.h if self.cell == "h" else self.h / 2)

    @cached_property
    def layout(self) -> "Layout":
        return layout(self)

    @property
    def lo(self) -> tuple[float, float, float]:
        return (0.0, 0.0, 0.0)

    @property
    def hi(self) -> tuple[float, float, float]:
        return self.layout.box

    @cached_property
    def dims(self) -> tuple[int, int, int]:
        """Grid cells per axis: the box in cells of cell_size (positions clamped into it)."""
        return tuple(max(1, math.ceil(b / self.cell_size)) for b in self.hi)

    @property
    def morton_masks(self) -> tuple[int, int, int]:
        """The bits of a Morton cell id that belong to x, y and z. From the lowest id bit up, round
        by round, each axis that still has bits takes the next one (x, then y, then z); an axis of
        G cells has the bits of G - 1. With equal counts this is the classic 3-D Morton code; a
        flat box's short axis runs out first, so ids stay below 2^(bits of all three) rather than
        a cube of the longest axis (up to 8x the box's cells, not 26x for the dam break's box)."""
        bits = [(g - 1).bit_length() for g in self.dims]
        masks, position = [0, 0, 0], 0
        for b in range(max(bits)):
            for axis in range(3):
                if b < bits[axis]:
                    masks[axis] |= 1 << position
                    position += 1
        return tuple(masks)

    @property
    def cells(self) -> int:
        """Linear cell ids: 0 .. cells - 1 (Morton ids include some of no cell in the box)."""
        if self.cell_order == "morton":
            return 1 << sum(m.bit_count() for m in self.morton_masks)
        gx, gy, gz = self.dims
        return gx * gy * gz

    @cached_property
    def inv_cell(self) -> float:
        return f32(1.0 / self.cell_size)


@dataclass(frozen=True)
class Layout:
    spacing: float
    counts: tuple[int, int, int]  # lattice points per axis (x, y, z); the first n are used
    box: tuple[float, float, float]
    column: tuple[float, float, float] = field(default=(0.0, 0.0, 0.0))  # the block's extent


def lattice_density(spacing: float, h: float, c6: float) -> float:
    """poly6 density of an interior particle of a cubic lattice (self included)."""
    r = int(math.ceil(h / spacing))
    ax = np.arange(-r, r + 1) * spacing
    x, y, z = np.meshgrid(ax, ax, ax, indexing="ij")
    q = np.maximum(h * h - (x * x + y * y + z * z), 0.0)
    return float(c6 * np.sum(q**3))


def dam_spacing(scene: Scene) -> float:
    """The lattice spacing at which an interior particle's density is rho0 (bisection): the block
    starts at rest density, its surface below it."""
    c6 = 315.0 * scene.mass / (64.0 * math.pi * scene.h**9)
    lo, hi = 0.3 * scene.h, 1.0 * scene.h
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        if lattice_density(mid, scene.h, c6) > scene.rho0:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


def layout(model: Model) -> Layout:
    n, scene = max(model.n, 1), model.scene
    if scene.name == "warp-example":
        # example_sph's block: nr x 4 nr x nr lattice points of spacing h (nr = 25 at 62,500), in its
        # order (z fastest, then y, then x); the box is 4 nr h per side (its 80 at nr = 25)
        nr = max(1, math.ceil((n / 4) ** (1 / 3) - 1e-9))
        while nr * 4 * nr * nr < n:
            nr += 1
        side = f32(4 * nr * scene.h)
        return Layout(scene.h, (nr, 4 * nr, nr), (side, side, side), (nr * scene.h, 4 * nr * scene.h, nr * scene.h))
    # dam break: a column a wide (x), 2a tall (y), a deep (z) at x = 0; the box is 4a long, 2a + a
    # tall and a deep (the column touches the back, bottom and side walls)
    s = dam_spacing(scene)
    nx = max(1, round((n / 2) ** (1 / 3)))
    ny = max(1, math.ceil(n / (nx * nx)))
    a = nx * s
    return Layout(s, (nx, ny, nx), (f32(4 * a), f32(ny * s + a), f32(a)), (a, ny * s, a))


def initial_state(model: Model, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Seeded (the same for every backend): the scene's lattice block with Gaussian jitter of
    0.001 h per axis, velocities uniform in +-0.01 sqrt(|g| h) per axis (so viscosity acts in the
    benchmark's step). (n, 3) float32 each."""
    n, lay, scene = model.n, model.layout, model.scene
    cx, cy, cz = lay.counts
    t = np.arange(n)
    if scene.name == "warp-example":  # example_sph's index order
        iz, iy, ix = t % cz, (t // cz) % cy, (t // (cz * cy)) % cx
        base = np.stack([ix, iy, iz], 1) * lay.spacing
    else:  # layers from the bottom: x fastest, then z, then y
        ix, iz, iy = t % cx, (t // cx) % cz, t // (cx * cz)
        base = (np.stack([ix, iy, iz], 1) + 0.5) * lay.spacing
    x = base + rng.normal(0.0, 0.001 * scene.h, (n, 3))
    x = np.clip(x, 0.0, np.array(lay.box) * (1 - 1e-6))
    speed = 0.01 * math.sqrt(abs(scene.g) * scene.h)
    v = rng.uniform(-speed, speed, (n, 3))
    return x.astype(F32), v.astype(F32)


# ---- the float64 reference --------------------------------------------------------------------
def pairs(x: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
    """Every ordered pair (i, j), i != j, with |x_i - x_j| < h in float64 (a k-d tree: exact, and
    fast enough for the references at 2^20)."""
    from scipy.spatial import cKDTree

    x = np.asarray(x, np.float64)
    if len(x) < 2:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    p = cKDTree(x).query_pairs(h, output_type="ndarray")
    if len(p):
        d = x[p[:, 1]] - x[p[:, 0]]
        p = p[np.einsum("ij,ij->i", d, d) < h * h]  # strictly inside
    i = np.concatenate([p[:, 0], p[:, 1]])
    j = np.concatenate([p[:, 1], p[:, 0]])
    return i, j


def reference_step(x: np.ndarray, v: np.ndarray, model: Model) -> dict[str, np.ndarray]:
    """One step in float64 from float32 inputs, with what the check's bounds need per particle:
    rho, a, x', v', the neighbour count k (self included), and the magnitude sums S (sum of |each
    pair term| / rho_i) and P (the pressure forces' sensitivity: sum CS (h - r)^2 k rho / rho_j)."""
    n = len(x)
    x64, v64 = np.asarray(x, np.float64), np.asarray(v, np.float64)
    h, h2 = model.h, model.h2
    i, j = pairs(x64, h)
    d = x64[j] - x64[i]
    r2 = np.einsum("ij,ij->i", d, d)
    w = (h2 - r2) ** 3
    rho = model.c6 * (np.bincount(i, w, minlength=n) + h2**3)
    count = np.bincount(i, minlength=n) + 1
    p = model.k * (rho - model.rho0)
    r = np.sqrt(r2)
    with np.errstate(invalid="ignore", divide="ignore"):
        unit = np.where(r[:, None] > 0, d / r[:, None], 0.0)
    hr = h - r
    fp = -(model.cs * (p[i] + p[j]) / (2 * rho[j]) * hr * hr)[:, None] * unit
    fv = (model.cv * hr / rho[j] * (r > 0))[:, None] * (v64[j] - v64[i])  # a pair at distance 0 adds nothing
    f = np.stack([np.bincount(i, fp[:, c] + fv[:, c], minlength=n) for c in range(3)], 1)
    g = np.array(model.gravity)
    a = f / rho[:, None] + g
    mag = np.bincount(i, np.linalg.norm(fp, axis=1) + np.linalg.norm(fv, axis=1), minlength=n) / rho
    sens = np.bincount(i, np.abs(model.cs) * hr * hr * model.k * (rho[i] + rho[j]) / (2 * rho[j]),
                       minlength=n) / rho
    # how fast each pair's terms change with its distance (the distances carry the coordinates'
    # rounding, u |x| absolute: near r = h that is a large relative error of h - r)
    with np.errstate(invalid="ignore", divide="ignore"):
        slope_p = np.abs(model.cs * (p[i] + p[j]) / (2 * rho[j])) * np.where(r > 0, 2 * hr + hr * hr / r, 0.0)
    slope_v = model.cv / rho[j] * np.linalg.norm(v64[j] - v64[i], axis=1) * (r > 0)
    lip_a = np.bincount(i, slope_p + slope_v, minlength=n) / rho
    lip_rho = model.c6 * np.bincount(i, 6 * r * (h2 - r2) ** 2, minlength=n)
    v1 = v64 + model.dt * a
    x1 = x64 + model.dt * v1
    xf, vf = x1.copy(), v1.copy()
    if model.walls:
        x1, v1 = walls(x1, v1, model)
    return {"rho": rho, "a": a, "x": x1, "v": v1, "x_free": xf, "v_free": vf, "count": count,
            "S": mag, "P": sens, "L_a": lip_a, "L_rho": lip_rho}


def walls(x: np.ndarray, v: np.ndarray, model: Model) -> tuple[np.ndarray, np.ndarray]:
    lo, hi, e = np.array(model.lo), np.array(model.hi), model.restitution
    x, v = x.copy(), v.copy()
    out = (x < lo) | (x > hi)
    x = np.clip(x, lo, hi)
    v[out] *= -e
    return x, v


@dataclass
class Comparison:
    ok: bool
    max_abs_err: float
    rel_err: float
    tolerance: float
    detail: str


def bounds(x: np.ndarray, v: np.ndarray, ref: dict, model: Model) -> dict[str, np.ndarray]:
    """Per-particle bounds on float32 results (u = 2^-24; k_i neighbours, self included; X the
    largest coordinate: every float32 distance carries an absolute error dr <= 4 u X from the
    coordinates' rounding, whatever the summation order):
    rho:  u (k_i + 16) rho_i (k_i positive terms, each a product of a few roundings) + 2 dr L_rho,
          L_rho = C6 m sum 6 r (h^2 - r^2)^2 (the terms' slope in r);
    a:    8 u (k_i + 16) (S_i + P_i) + 2 dr L_a + 2 u |a_i|: S_i sums |each pair term| / rho_i,
          P_i the pressure terms' sensitivity to rho (p = k (rho - rho0) carries absolute error
          k u (k + 16) rho), L_a the pair terms' slope in r (near r = h, h - r is mostly rounding);
    v':   dt bound_a + 2 u (|v'| + |v|);  x': dt bound_v + 2 u (|x'| + dt |v'|) + u |x|."""
    X = float(np.max(np.abs(x))) if len(x) else 0.0
    dr = 4 * U * (X + model.h)
    q = ref["count"] + 16
    b_rho = U * q * ref["rho"] + 2 * dr * ref["L_rho"]
    b_a = 8 * U * q * (ref["S"] + ref["P"]) + 2 * dr * ref["L_a"] + 2 * U * np.linalg.norm(ref["a"], axis=1)
    vn, v0 = np.linalg.norm(ref["v_free"], axis=1), np.linalg.norm(np.asarray(v, np.float64), axis=1)
    b_v = model.dt * b_a + 2 * U * (vn + v0)
    b_x = model.dt * b_v + 2 * U * (np.linalg.norm(ref["x_free"], axis=1) + model.dt * vn) \
        + U * np.linalg.norm(np.asarray(x, np.float64), axis=1)
    return {"rho": b_rho, "a": b_a, "v": b_v, "x": b_x}


def compare(x_in: np.ndarray, v_in: np.ndarray, got: dict, ref: dict, model: Model) -> Comparison:
    """got: x', v' (n, 3), rho (n,) float32. A particle whose free x' lies within its bound of a
    wall may take either branch of the wall test."""
    n = len(x_in)
    if n == 0:
        return Comparison(True, 0.0, 0.0, 0.0, "")
    b = bounds(x_in, v_in, ref, model)
    gx, gv, gr = (np.asarray(got[k], np.float64) for k in ("x", "v", "rho"))
    if not (np.isfinite(gx).all() and np.isfinite(gv).all() and np.isfinite(gr).all()):
        return Comparison(False, math.inf, math.inf, 0.0, "non-finite results")
    e_rho = np.abs(gr - ref["rho"])
    e_x = np.max(np.abs(gx - ref["x"]), axis=1)
    e_v = np.max(np.abs(gv - ref["v"]), axis=1)
    if model.walls:
        lo, hi = np.array(model.lo), np.array(model.hi)
        xf = ref["x_free"]
        near = np.any((np.abs(xf - lo) <= b["x"][:, None]) | (np.abs(xf - hi) <= b["x"][:, None]), axis=1)
        if near.any():  # the other branch: the free step, clamped where it is outside by more than the bound
            alt_x, alt_v = np.clip(xf, lo, hi), ref["v_free"].copy()
            far = (xf < lo - b["x"][:, None]) | (xf > hi + b["x"][:, None])
            alt_v[far] *= -model.restitution
            ax = np.max(np.abs(gx - alt_x), axis=1)
            av = np.max(np.abs(gv - alt_v), axis=1)
            e_x = np.where(near, np.minimum(e_x, ax), e_x)
            e_v = np.where(near, np.minimum(e_v, av), e_v)
    ratio = np.maximum.reduce([e_rho / b["rho"], e_x / b["x"], e_v / b["v"]])
    worst = int(np.argmax(ratio))
    ok = bool(ratio[worst] <= 1.0)
    rel = float(np.max(e_rho / ref["rho"]))
    detail = "" if ok else (f"particle {worst}: |rho err| {e_rho[worst]:.3g} (bound {b['rho'][worst]:.3g}), "
                            f"|x' err| {e_x[worst]:.3g} (bound {b['x'][worst]:.3g}), |v' err| {e_v[worst]:.3g} "
                            f"(bound {b['v'][worst]:.3g})")
    return Comparison(ok, float(max(e_x.max(), e_v.max())), rel, float(b["x"][worst]), detail)


def model_for(params: dict) -> Model:
    return Model(int(params["n"]), SCENE[str(params.get("scene", "dam-break"))], str(params.get("cell_size", "h")),
                 cell_order=str(params.get("cell_order", "row-major")))
