"""The particle model: its constants, the seeded initial state, a neighbour-pair finder over the
uniform grid, and the float64 NumPy reference step with the per-particle error bound the check
allows. The workload's docstring (gpgpu/workloads/particles/__init__.py) states the model; this
module is that statement in code, and every implementation reads its numbers from here.

Every constant is rounded to float32 once (`f32`), and the reference computes in float64 from
those float32 values and the float32 inputs: the reference and the kernels compute the same
function, the reference without rounding.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

U = 2.0**-24  # float32 unit roundoff
BOUND_C = 4  # the c of the velocity bound; see reference_step
BOUND_SLACK = 8  # the + 8 beside k_i in the velocity bound

# The CUDA particles sample's packing: r = 1/64 at N = 16384, kept at every N.
SAMPLE_N, SAMPLE_RADIUS = 16384, 1.0 / 64.0
# The initial jittered lattice (in units of r): spacing along x and z, along y (below 2r: the
# layers overlap), jitter (uniform, +-, per axis) and the initial speed (uniform, +-, per axis).
SPACING_XZ, SPACING_Y, JITTER = 2.05, 1.95, 0.05
INITIAL_SPEED = 0.002
LATTICE_TOP = 0.9  # y of the top layer (lower for large radii: at least 1.2 r below the wall)


def f32(value: float) -> float:
    """The float32 value nearest `value`, as a Python float (exact in float64)."""
    return float(np.float32(value))


def f32v(values) -> tuple[float, float, float]:
    return tuple(f32(v) for v in values)


@dataclass(frozen=True)
class Constants:
    """The physical constants of one step (mass 1 for every particle). Defaults: the CUDA sample's
    with its force-into-velocity quirk undone (its collide adds F to v, no dt: with dt = 0.5,
    k_s = 0.5 / dt, k_d = 0.02 / dt, k_t = 0.1 / dt), plus a linear wind drag the sample lacks.
    Tests switch parts off (gravity, drag, walls, collider) with `replace`."""

    dt: float = 0.5
    gravity: tuple[float, float, float] = (0.0, -3e-4, 0.0)
    drag: float = 0.02  # c_w: a = c_w (w - v); dt c_w = 1 % of the relative velocity per step
    wind: tuple[float, float, float] = (0.004, 0.0, 0.002)
    spring: float = 1.0  # k_s
    damping: float = 0.04  # k_d
    shear: float = 0.2  # k_t
    restitution: float = 0.5  # e (the sample's boundaryDamping -0.5)
    walls: bool = True
    collider: bool = True
    collider_centre: tuple[float, float, float] = (0.0, -0.5, 0.0)
    collider_radius: float = 0.25

    def without(self, *parts: str) -> "Constants":
        """These constants with gravity / drag / walls / collider switched off."""
        changes: dict = {}
        for part in parts:
            if part == "gravity":
                changes["gravity"] = (0.0, 0.0, 0.0)
            elif part == "drag":
                changes["drag"] = 0.0
            elif part in ("walls", "collider"):
                changes[part] = False
            else:
                raise ValueError(f"unknown part {part!r}: gravity, drag, walls, collider")
        return replace(self, **changes)


DEFAULT_CONSTANTS = Constants()


@dataclass(frozen=True)
class Model:
    """The constants for N particles, every number rounded to float32 as the kernels hold it."""

    n: int
    constants: Constants = field(default_factory=Constants)

    @property
    def radius(self) -> float:
        return f32(SAMPLE_RADIUS * (SAMPLE_N / self.n) ** (1.0 / 3.0))

    @property
    def diam(self) -> float:
        return 2.0 * self.radius  # exact

    @property
    def diam2(self) -> float:
        return f32(self.diam * self.diam)

    @property
    def inv_diam(self) -> float:
        return f32(1.0 / self.diam)

    @property
    def grid(self) -> int:
        """Cells per side: G = floor(1 / r), so the cell size 2 / G >= 2r."""
        return max(1, math.floor(1.0 / self.radius))

    @property
    def cells(self) -> int:
        return self.grid ** 3

    @property
    def half_g(self) -> float:
        """cell = floor((x + 1) * G / 2): 1 / cell size, exact in float32."""
        return self.grid / 2.0

    @property
    def limit(self) -> float:
        """The walls: |x| <= 1 - r per axis."""
        return f32(1.0 - self.radius)

    @property
    def dt(self) -> float:
        return f32(self.constants.dt)

    @property
    def gravity(self) -> tuple[float, float, float]:
        return f32v(self.constants.gravity)

    @property
    def wind(self) -> tuple[float, float, float]:
        return f32v(self.constants.wind)

    @property
    def drag(self) -> float:
        return f32(self.constants.drag)

    @property
    def spring(self) -> float:
        return f32(self.constants.spring)

    @property
    def damping(self) -> float:
        return f32(self.constants.damping)

    @property
    def shear(self) -> float:
        return f32(self.constants.shear)

    @property
    def restitution(self) -> float:
        return f32(self.constants.restitution)

    @property
    def collider_radius(self) -> float:
        """R, shrunk to keep a gap of 2r above the floor (R <= 0.5 - 2r at the default centre), so
        that neither the wall clamp can push a particle into the sphere nor the sphere push one
        out of the box: below 0.25 for r > 1/8 (N < 32), 0 (no collider) for r >= 1/4 (N <= 4)."""
        c = self.constants
        floor_gap = 1.0 - abs(c.collider_centre[1]) - 2.0 * self.radius
        return max(0.0, min(c.collider_radius, floor_gap))

    @property
    def has_collider(self) -> bool:
        return bool(self.constants.collider) and self.collider_radius > 0.0

    @property
    def centre(self) -> tuple[float, float, float]:
        return f32v(self.constants.collider_centre)

    @property
    def col_r(self) -> float:
        """R + r: a particle's centre is pushed out to this distance from the sphere's."""
        return f32(self.collider_radius + self.radius)


def model_for(params: dict, constants: Constants | None = None) -> Model:
    return Model(int(params["n"]), constants or DEFAULT_CONSTANTS)


# ---- initial state --------------------------------------------------------------------------
def initial_state(n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """A jittered lattice filling a cube in the upper half of the box, (n, 3) float32 positions
    and velocities. Spacing 2.05 r along x and z, 1.95 r along y (layers overlap by 0.05 r, 2.5 %
    of 2r), jitter +-0.05 r per axis: about three quarters of the vertical neighbours and a
    quarter of the horizontal ones are in contact (overlaps up to 0.15 r), nothing is near the
    walls or the collider. Velocities uniform in +-0.002 per axis."""
    r = Model(n).radius
    m = max(1, math.ceil(round(n ** (1.0 / 3.0), 9)))
    while m ** 3 < n:
        m += 1
    i = np.arange(n)
    a, c, b = i % m, (i // m) % m, i // (m * m)  # x fastest, then z, then y layers from the top
    sx, sy = SPACING_XZ * r, SPACING_Y * r
    top = min(LATTICE_TOP, 1.0 - 2.2 * r)
    x = np.empty((n, 3), np.float64)
    x[:, 0] = (a - (m - 1) / 2.0) * sx
    x[:, 1] = top - b * sy
    x[:, 2] = (c - (m - 1) / 2.0) * sx
    x += rng.uniform(-JITTER * r, JITTER * r, (n, 3))
    v = rng.uniform(-INITIAL_SPEED, INITIAL_SPEED, (n, 3))
    return x.astype(np.float32), v.astype(np.float32)


# ---- the uniform grid and its neighbour pairs -------------------------------------------------
def cell_coords(x: np.ndarray, model: Model) -> np.ndarray:
    """(n, 3) int64 cell coordinates, clamp(floor((x + 1) G / 2), 0, G - 1), in x's precision."""
    q = np.floor((x + x.dtype.type(1.0)) * x.dtype.type(model.half_g))
    return np.clip(q, 0, model.grid - 1).astype(np.int64)


def cell_ids(coords: np.ndarray, grid: int) -> np.ndarray:
    """Linear cell id (z G + y) G + x."""
    return (coords[:, 2] * grid + coords[:, 1]) * grid + coords[:, 0]


# The half neighbourhood: each unordered pair of adjacent cells once. With the grid sorted by
# cell, cells x-1, x, x+1 of one (y, z) row are one contiguous range; the rows above (dz, dy) >
# (0, 0) lexicographically are taken whole, the particle's own row only after the particle itself.
HALF_ROWS = ((0, 1), (1, -1), (1, 0), (1, 1))  # (dz, dy)


def sorted_grid(x: np.ndarray, model: Model) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """order (stable by cell id), cell coordinates in sorted order, cell_start (G^3 + 1)."""
    coords = cell_coords(x, model)
    ids = cell_ids(coords, model.grid)
    order = np.argsort(ids, kind="stable")
    start = np.zeros(model.cells + 1, np.int64)
    np.cumsum(np.bincount(ids, minlength=model.cells), out=start[1:])
    return order, coords[order], start


def half_pair_candidates(coords: np.ndarray, start: np.ndarray, grid: int) -> tuple[np.ndarray, np.ndarray]:
    """Candidate pairs (a, b), a < b in sorted order, of particles in adjacent cells (each
    unordered pair once): `coords` are the sorted particles' cells, `start` the cell offsets."""
    n = len(coords)
    cx, cy, cz = coords[:, 0], coords[:, 1], coords[:, 2]
    lo_x, hi_x = np.maximum(cx - 1, 0), np.minimum(cx + 1, grid - 1)
    own = np.arange(n, dtype=np.int64)
    begins = [own + 1]
    ends = [start[(cz * grid + cy) * grid + hi_x + 1]]
    for dz, dy in HALF_ROWS:
        y, z = cy + dy, cz + dz
        ok = (y >= 0) & (y < grid) & (z < grid)
        row = (np.where(ok, z, 0) * grid + np.where(ok, y, 0)) * grid
        b = start[row + lo_x]
        e = np.where(ok, start[row + hi_x + 1], b)
        begins.append(b)
        ends.append(e)
    begin = np.concatenate(begins)
    count = np.maximum(np.concatenate(ends) - begin, 0)
    total = int(count.sum())
    first = np.repeat(np.tile(own, len(begins)), count)
    offsets = np.cumsum(count) - count
    second = np.arange(total, dtype=np.int64) - np.repeat(offsets - begin, count)
    return first, second


def find_pairs(x: np.ndarray, model: Model) -> tuple[np.ndarray, np.ndarray]:
    """Every pair (i, j), i < j, with 0 < |x_j - x_i| < 2r, decided in x's precision (float64 for
    the reference), through the grid."""
    order, coords, start = sorted_grid(x, model)
    a, b = half_pair_candidates(coords, start, model.grid)
    i, j = order[a], order[b]
    d = x[j] - x[i]
    d2 = np.einsum("ij,ij->i", d, d)
    keep = (d2 > 0) & (d2 < model.diam ** 2)
    i, j = i[keep], j[keep]
    swap = i > j
    i[swap], j[swap] = j[swap], i[swap].copy()
    return i, j


def brute_pairs(x: np.ndarray, model: Model) -> tuple[np.ndarray, np.ndarray]:
    """The same pairs by testing all of them (O(n^2) memory: small n only, for the tests)."""
    d = x[None, :, :] - x[:, None, :]
    d2 = np.einsum("ijk,ijk->ij", d, d)
    i, j = np.nonzero(np.triu((d2 > 0) & (d2 < model.diam ** 2), 1))
    return i, j


def neighbour_counts(n: int, i: np.ndarray, j: np.ndarray) -> np.ndarray:
    return np.bincount(i, minlength=n) + np.bincount(j, minlength=n)


# ---- the float64 reference step -----------------------------------------------------------
def pair_forces(x: np.ndarray, v: np.ndarray, i: np.ndarray, j: np.ndarray, model: Model) -> np.ndarray:
    """F_ij, the force on i from j, for each pair (rows): d = x_j - x_i, n = d / |d|,
    delta = 2r - |d|, v_rel = v_j - v_i, v_t = v_rel - (v_rel . n) n,
    F = -k_s delta n + (delta / 2r) (k_d v_rel + k_t v_t)."""
    d = x[j] - x[i]
    dist = np.sqrt(np.einsum("ij,ij->i", d, d))
    nrm = d / dist[:, None]
    delta = model.diam - dist
    vrel = v[j] - v[i]
    vt = vrel - np.einsum("ij,ij->i", vrel, nrm)[:, None] * nrm
    return (-model.spring * delta)[:, None] * nrm + (delta / model.diam)[:, None] * (
        model.damping * vrel + model.shear * vt)


def scatter_add(n: int, index: np.ndarray, values: np.ndarray) -> np.ndarray:
    """Sum of rows of `values` per index, (n, 3)."""
    return np.stack([np.bincount(index, values[:, k], minlength=n) for k in range(3)], axis=1)


def norm(a: np.ndarray) -> np.ndarray:
    return np.sqrt(np.einsum("ij,ij->i", a, a))


def reference_step(x32: np.ndarray, v32: np.ndarray, model: Model) -> dict[str, np.ndarray]:
    """One step in float64 and its per-particle error bound.

    Forces and external accelerations are computed from the step's input state (x, v):
    v' = v + dt (g + c_w (w - v) + sum_j F_ij), x' = x + dt v', then the walls, then the collider.

    The bound on a float32 evaluation (max over the three components of |got - ref|):
        bound_v = c u (k_i + 8) dt A_i + 2u (|v'| + |v|),   c = 4, u = 2^-24,
        A_i = |g| + c_w (|w| + |v_i|) + sum_j M_ij,  M_ij = k_s 2r + (k_d + 2 k_t) |v_j - v_i|,
    k_i the neighbour count. Why: M_ij bounds every term of F_ij before it cancels (delta <= 2r,
    delta / 2r <= 1, |v_t| <= |v_rel|). One pair costs about ten roundings relative to M_ij: d and
    v_rel are single subtractions of exact inputs (u each), |d| carries ~2u and delta = 2r - |d|
    cancels, so its error is ~3u of 2r, not of delta; n, v_t and the products add a few more, and
    GLSL allows 2.5 ulp for a division and 3 for sqrt. Summing k_i such terms and the three
    external ones adds (k_i + 3) u sum |terms| <= (k_i + 3) u A_i. In all <= (k_i + ~16) u A_i,
    which c (k_i + 8) with c = 4 covers with room. The last term is the rounding of v + dt a.
    A pair whose distance is within rounding of 2r may be in one set and not the other: its
    force is continuous at first touch (delta -> 0 switches spring and damping off together), so
    it contributes a few ulp of M_ij, inside the same bound (the + 8 is its slack).
        bound_x = dt bound_v + 2u (|x'| + dt |v'|) + u.
    Walls clamp (1-Lipschitz) and multiply by -e (e <= 1); the collider's push and reflection
    amplify by at most (R + r) / |x - c| and add the normal's error times (1 + e)|v|: added where
    a particle is pushed. A wall or collider decision within a bound of its threshold may go
    either way in float32: the reflection is not continuous, so such particles are `ambiguous`
    and the check also accepts the step with those decisions flipped (`alt_x`, `alt_v`).
    """
    n = len(x32)
    x, v = x32.astype(np.float64), v32.astype(np.float64)
    i, j = find_pairs(x, model)
    force = np.zeros((n, 3))
    k = neighbour_counts(n, i, j).astype(np.float64)
    magnitude = np.zeros(n)
    if len(i):
        f = pair_forces(x, v, i, j, model)
        force = scatter_add(n, i, f) - scatter_add(n, j, f)
        m_ij = model.spring * model.diam + (model.damping + 2 * model.shear) * norm(v[j] - v[i])
        magnitude = np.bincount(i, m_ij, minlength=n) + np.bincount(j, m_ij, minlength=n)
    g, w = np.array(model.gravity), np.array(model.wind)
    accel = g + model.drag * (w - v) + force
    v_pre = v + model.dt * accel
    x_pre = x + model.dt * v_pre
    a_mag = np.linalg.norm(g) + model.drag * (np.linalg.norm(w) + norm(v)) + magnitude
    bound_v = BOUND_C * U * (k + BOUND_SLACK) * model.dt * a_mag + 2 * U * (norm(v_pre) + norm(v))
    bound_x = model.dt * bound_v + 2 * U * (norm(x_pre) + model.dt * norm(v_pre)) + U
    out = boundaries(x_pre, v_pre, bound_x, bound_v, model)
    x1, v1, bx, bv, near_walls, near_collider = out
    ambiguous = np.flatnonzero(near_walls.any(axis=1) | near_collider)
    result = {"x": x1, "v": v1, "bound_x": bx, "bound_v": bv, "neighbours": k,
              "ambiguous": ambiguous}
    if ambiguous.size:
        alt = boundaries(x_pre[ambiguous], v_pre[ambiguous], bound_x[ambiguous], bound_v[ambiguous], model,
                         near_walls[ambiguous], near_collider[ambiguous])
        result.update(alt_x=alt[0], alt_v=alt[1], alt_bound_x=alt[2], alt_bound_v=alt[3])
    return result


def boundaries(x_pre: np.ndarray, v_pre: np.ndarray, bound_x: np.ndarray, bound_v: np.ndarray, model: Model,
               flip_walls: np.ndarray | None = None, flip_collider: np.ndarray | None = None):
    """Walls, then the sphere collider, on the integrated state; with `flip_*` those decisions
    are taken the other way (the outcome float32 may reach near a threshold). Returns
    (x, v, bound_x, bound_v, near_walls (n, 3), near_collider (n,))."""
    x, v = x_pre.copy(), v_pre.copy()
    bx, bv = bound_x.copy(), bound_v.copy()
    e, lim = model.restitution, model.limit
    near_walls = np.zeros(x.shape, bool)
    near_collider = np.zeros(len(x), bool)
    if model.constants.walls:
        eps = (bx + 2 * U)[:, None]
        near_hi, near_lo = np.abs(x_pre - lim) <= eps, np.abs(x_pre + lim) <= eps
        near_walls = near_hi | near_lo
        hi, lo = x_pre > lim, x_pre < -lim
        if flip_walls is not None:
            hi = np.where(flip_walls & near_hi, ~hi, hi)
            lo = np.where(flip_walls & near_lo & ~near_hi, ~lo, lo)
        x = np.where(hi, lim, np.where(lo, -lim, x))
        v = np.where(hi | lo, -e * v, v)
        hit = (hi | lo).any(axis=1)
        bv = bv + np.where(hit, U * norm(v), 0.0)
        bx = bx + U
    if model.has_collider:
        c, col_r = np.array(model.centre), model.col_r
        dc = x - c
        dist = norm(dc)
        near_collider = np.abs(dist - col_r) <= 2 * bx + 4 * U * col_r
        inside = (dist < col_r) & (dist > 0)
        if flip_collider is not None:
            inside = np.where(flip_collider & (dist > 0), ~inside, inside)
        if inside.any():
            at = np.flatnonzero(inside)
            nrm = dc[at] / dist[at, None]
            x[at] = c + nrm * col_r
            vn = np.einsum("ij,ij->i", v[at], nrm)
            inward = vn < 0
            v[at] = np.where(inward[:, None], v[at] - ((1 + e) * vn)[:, None] * nrm, v[at])
            speed = norm(v_pre[at])
            normal_err = 2 * bx[at] / dist[at] + 4 * U
            bv[at] = (2 + e) * bv[at] + 2 * (1 + e) * speed * normal_err + 4 * U * speed
            bx[at] = 2 * bx[at] * np.maximum(1.0, col_r / dist[at]) + 8 * U * (np.linalg.norm(c) + col_r)
    return x, v, bx, bv, near_walls, near_collider


# ---- comparing a float32 step with the reference --------------------------------------------
@dataclass
class Comparison:
    ok: bool
    max_abs_err: float
    rel_err: float
    tolerance: float
    detail: str


def compare(got_x: np.ndarray, got_v: np.ndarray, ref: dict, model: Model) -> Comparison:
    """The per-particle bounds of reference_step, either outcome for ambiguous particles, and the
    invariants: finite, inside the walls, outside the collider."""
    n = model.n
    gx, gv = np.asarray(got_x, np.float64).reshape(n, 3), np.asarray(got_v, np.float64).reshape(n, 3)
    finite = np.isfinite(gx).all(axis=1) & np.isfinite(gv).all(axis=1)
    if not finite.all():
        i = int(np.flatnonzero(~finite)[0])
        return Comparison(False, math.inf, math.inf, 0.0,
                          f"{int((~finite).sum())} particles not finite, first {i}: x {gx[i]}, v {gv[i]}")
    ex = np.abs(gx - ref["x"]).max(axis=1)
    ev = np.abs(gv - ref["v"]).max(axis=1)
    ratio = np.maximum(_ratio(ex, ref["bound_x"]), _ratio(ev, ref["bound_v"]))
    amb = ref["ambiguous"]
    flipped = 0
    if amb.size:
        ax = np.abs(gx[amb] - ref["alt_x"]).max(axis=1)
        av = np.abs(gv[amb] - ref["alt_v"]).max(axis=1)
        alt_ratio = np.maximum(_ratio(ax, ref["alt_bound_x"]), _ratio(av, ref["alt_bound_v"]))
        flipped = int(np.count_nonzero((alt_ratio < ratio[amb]) & (alt_ratio <= 1)))
        ratio[amb] = np.minimum(ratio[amb], alt_ratio)
    bad = np.flatnonzero(ratio > 1)
    worst = int(np.argmax(ratio)) if n else 0
    err = float(max(ex[worst], ev[worst])) if n else 0.0
    tol = float(ref["bound_x"][worst] if ex[worst] / max(ref["bound_x"][worst], 1e-300) >= ev[worst] / max(
        ref["bound_v"][worst], 1e-300) else ref["bound_v"][worst]) if n else 0.0
    scale = float(np.abs(ref["x"]).max()) if n else 1.0
    rel = float(max(ex.max(), ev.max()) / scale) if n else 0.0
    detail = (f"worst particle {worst}: error {err:.3g} against its bound {tol:.3g} (ratio {ratio[worst]:.3g}); "
              f"{amb.size} near a wall or collider threshold ({flipped} took the other branch)")
    if bad.size:
        i = int(bad[0])
        return Comparison(False, err, rel, tol, f"{bad.size} particles outside their bound, first {i}: "
                          f"x {gx[i]} want {ref['x'][i]}, v {gv[i]} want {ref['v'][i]}; " + detail)
    lim = model.limit
    if model.constants.walls:
        outside = np.flatnonzero((np.abs(gx) > lim * (1 + 2 * U)).any(axis=1))
        if outside.size:
            i = int(outside[0])
            return Comparison(False, err, rel, tol, f"{outside.size} particles outside the walls |x| <= {lim}, "
                              f"first {i} at {gx[i]}")
    if model.has_collider:
        dist = norm(gx - np.array(model.centre))
        inside = np.flatnonzero(dist < model.col_r - (ref["bound_x"] * 2 + 4 * U))
        if inside.size:
            i = int(inside[0])
            return Comparison(False, err, rel, tol, f"{inside.size} particles inside the collider (R + r = "
                              f"{model.col_r:.6g}), first {i} at distance {dist[i]:.6g}")
    return Comparison(True, err, rel, tol, detail)


def _ratio(err: np.ndarray, bound: np.ndarray) -> np.ndarray:
    return np.divide(err, bound, out=np.where(err > 0, np.inf, 0.0), where=bound > 0)


def momentum_bound(x32: np.ndarray, v32: np.ndarray, model: Model) -> float:
    """With gravity, drag, walls and collider off, sum_i v'_i = sum_i v_i exactly (F_ij = -F_ji);
    a float32 step breaks it only by each particle's rounding, so |sum v' - sum v| (per component)
    <= sum_i bound_v_i of reference_step."""
    return float(reference_step(x32, v32, model)["bound_v"].sum())
