"""The cloth of Warp's examples/benchmarks/benchmark_cloth*.py, written down once: the grid, its
springs (the benchmark's own list, and the same springs as a CSR adjacency and as the 12 stencil
offsets), the sphere collider, and the float64 NumPy reference substep.

Grid: dim x dim particles at spacing 0.1 in the x-z plane (y = 0), particle (ix, iy) at
(0.1 ix, 0, 0.1 iy) with index iy dim + ix. Mass 0.1 (inverse mass 10); the two corners of the
first row (ix = 0 and ix = dim - 1 at iy = 0) are pinned (inverse mass 0).

Springs (Provot's three kinds), k_e = 1000 and k_d = 10 each: structural (ix +- 1, iy +- 1), shear
(both diagonals) and bend (ix +- 2, iy +- 2). Rest lengths are the float32 lengths of the flat grid
(0.1, 0.1 sqrt 2, 0.2 as float32: the benchmark's per-spring np.linalg.norm in float64 rounds to these
three values for every dim up to 2048); the reference uses those float32 values, exactly.

Per spring (i, j): x_ij = x_i - x_j, l = |x_ij|, d = x_ij / l, c = l - L0, dc/dt = d . (v_i - v_j),
f_s = d (k_e c + k_d dc/dt); f_i -= f_s, f_j += f_s. Every particle with w > 0 then steps by
semi-implicit Euler, v += (f w + g) dt, x += v dt, with g = (0, -9.8, 0) (benchmark_cloth_numpy's
value; benchmark_cloth_warp.py uses -9.81) and dt = 1/960 s (60 frames a second, 16 substeps a
frame, the benchmark's schedule). A pinned particle (w = 0) keeps its position and velocity bit for
bit. Explicit springs are stable while omega dt < 2: omega_max^2 <= 2 w sum(k_e) = 2 * 10 * 12 * 1000,
omega_max ~ 490 /s, omega_max dt ~ 0.51.

The sphere collider (collider=sphere; the benchmark has none): centre (S/2, -R, S/2) below the
middle of the cloth, radius R = S/4, S = 0.1 (dim - 1) the cloth's side: the sphere touches the flat
cloth's plane from below. After the Euler step a moving particle inside it (|x - c| < R) is
projected onto its surface, x = c + R n with n = (x - c)/|x - c|, and the inward part of its
velocity removed, v -= min(v . n, 0) n.

Initial state of a cell: the flat cloth at rest advanced START_FRAMES frames by this float64
reference (with the cell's collider), then rounded to float32: the cloth hangs from its pins, the
springs near the pins are stretched and, with the collider, its middle lies on the sphere. The state
after that is the same for every backend and every seed (nothing in it is random).
"""

from __future__ import annotations

import functools
import math

import numpy as np

SPACING = 0.1
KE = 1000.0
KD = 10.0
MASS = 0.1
INV_MASS = 1.0 / MASS
GRAVITY = -9.8  # benchmark_cloth_numpy.py's g; benchmark_cloth_warp.py's is -9.81
FPS = 60
SUBSTEPS = 16  # a frame
DT = 1.0 / (FPS * SUBSTEPS)
KINDS = ("structural", "shear", "bend")
REST = tuple(float(np.float32(v)) for v in (SPACING, SPACING * math.sqrt(2.0), 2 * SPACING))
START_FRAMES = 4
SPHERE_FRACTION = 0.25  # the sphere's radius over the cloth's side
MAX_DEGREE = 12

# The 12 neighbours of a particle, (dx, dy, kind), in ascending neighbour index: the order the
# gather variants (CSR and stencil alike) sum a particle's springs in.
OFFSETS = ((0, -2, 2), (-1, -1, 1), (0, -1, 0), (1, -1, 1), (-2, 0, 2), (-1, 0, 0),
           (1, 0, 0), (2, 0, 2), (-1, 1, 1), (0, 1, 0), (1, 1, 1), (0, 2, 2))
# The 6 spring directions (dy, dx, kind), each spring once: (i, i + dy dim + dx).
DIRECTIONS = ((0, 1, 0), (0, 2, 2), (1, 0, 0), (2, 0, 2), (1, 1, 1), (1, -1, 1))


def side(dim: int) -> float:
    """The cloth's side in world units."""
    return SPACING * (dim - 1)


def particles(dim: int) -> int:
    return dim * dim


def spring_count(dim: int) -> int:
    """Structural 2 d (d-1), shear 2 (d-1)^2, bend 2 d (d-2)."""
    d = dim
    return 2 * d * (d - 1) + 2 * (d - 1) ** 2 + 2 * d * max(d - 2, 0)


def pinned(dim: int) -> np.ndarray:
    """Indices of the pinned particles (the first row's two corners)."""
    return np.unique(np.array([0, dim - 1]))


def flat_state(dim: int) -> tuple[np.ndarray, np.ndarray]:
    """The benchmark's initial cloth: float32 (n, 4) positions with the inverse mass in w, and
    (n, 4) zero velocities."""
    n = dim * dim
    iy, ix = np.divmod(np.arange(n), dim)
    x = np.zeros((n, 4), np.float32)
    x[:, 0] = SPACING * ix  # float64 products rounded once, as the benchmark's positions are
    x[:, 2] = SPACING * iy
    x[:, 3] = INV_MASS
    x[pinned(dim), 3] = 0.0
    return x, np.zeros((n, 4), np.float32)


def sphere(dim: int) -> tuple[np.ndarray, float]:
    """The collider's centre (3,) and radius, as the float32 values every kernel uses."""
    s = side(dim)
    radius = np.float32(SPHERE_FRACTION * s)
    centre = np.array([0.5 * s, -float(radius), 0.5 * s], np.float32)
    return centre, float(radius)


def springs(dim: int) -> tuple[np.ndarray, np.ndarray]:
    """The benchmark's spring list in its own order: (m, 2) int32 pairs (i, j) and (m,) uint8
    kinds (0 structural, 1 shear, 2 bend). benchmark_cloth.py walks the rows (for y, for x: the
    spring to x-1, to x-2, to the diagonal (x+1, y-1), to (x-1, y-1)), then the columns (for x, for
    y: to y-1, to y-2); i is always the particle being walked."""
    iy, ix = np.divmod(np.arange(dim * dim), dim)
    i = np.arange(dim * dim)
    row = [(ix > 0, i - 1, 0), (ix > 1, i - 2, 2), ((iy > 0) & (ix < dim - 1), i - dim + 1, 1),
           ((iy > 0) & (ix > 0), i - dim - 1, 1)]
    # rows: particle-major, then the four candidates in the benchmark's order
    valid = np.stack([v for v, _, _ in row], 1)
    other = np.stack([j for _, j, _ in row], 1)
    kind = np.broadcast_to(np.array([k for _, _, k in row]), valid.shape)
    first = (np.broadcast_to(i[:, None], valid.shape)[valid], other[valid], kind[valid])
    # columns: x outer, y inner
    col_i = np.arange(dim * dim).reshape(dim, dim).T.reshape(-1)  # index y dim + x, x-major
    cy = col_i // dim
    col = [(cy > 0, col_i - dim, 0), (cy > 1, col_i - 2 * dim, 2)]
    valid = np.stack([v for v, _, _ in col], 1)
    other = np.stack([j for _, j, _ in col], 1)
    kind = np.broadcast_to(np.array([k for _, _, k in col]), valid.shape)
    second = (np.broadcast_to(col_i[:, None], valid.shape)[valid], other[valid], kind[valid])
    pairs = np.stack([np.concatenate([first[0], second[0]]), np.concatenate([first[1], second[1]])], 1)
    return pairs.astype(np.int32), np.concatenate([first[2], second[2]]).astype(np.uint8)


def csr(dim: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Every particle's springs as a CSR adjacency, neighbours in OFFSETS order (ascending index):
    row offsets (n + 1,) uint32, neighbour indices (nnz,) uint32, kinds (nnz,) uint8; nnz is twice
    the spring count (each spring appears at both ends)."""
    n = dim * dim
    iy, ix = np.divmod(np.arange(n), dim)
    valid = np.stack([(ix + dx >= 0) & (ix + dx < dim) & (iy + dy >= 0) & (iy + dy < dim)
                      for dx, dy, _ in OFFSETS], 1)
    other = np.arange(n)[:, None] + np.array([dy * dim + dx for dx, dy, _ in OFFSETS])[None, :]
    kinds = np.broadcast_to(np.array([k for _, _, k in OFFSETS], np.uint8), valid.shape)
    rows = np.zeros(n + 1, np.uint32)
    np.cumsum(valid.sum(1), out=rows[1:])
    return rows, other[valid].astype(np.uint32), kinds[valid].copy()


def rest_lengths(kinds: np.ndarray) -> np.ndarray:
    """The float32 rest length of each spring kind."""
    return np.asarray(REST, np.float32)[kinds]


# ---- the float64 reference ------------------------------------------------------------------
def _slices(d: int, n: int) -> tuple[slice, slice]:
    """Along one axis of length n: the slice of p and of q = p + d (both in range)."""
    return (slice(0, n - d), slice(d, n)) if d >= 0 else (slice(-d, n), slice(0, n + d))


def forces64(x: np.ndarray, v: np.ndarray, dim: int) -> np.ndarray:
    """Spring forces, float64, (3, dim, dim) state in and out (component, iy, ix). Each spring is
    evaluated once per direction on whole slices and scattered to both ends: a formulation of its
    own, independent of the kernels' gathers and of the benchmark's spring list."""
    f = np.zeros_like(x)
    for dy, dx, kind in DIRECTIONS:
        (py, qy), (px, qx) = _slices(dy, dim), _slices(dx, dim)
        xij = x[:, py, px] - x[:, qy, qx]
        vij = v[:, py, px] - v[:, qy, qx]
        length = np.sqrt(xij[0] * xij[0] + xij[1] * xij[1] + xij[2] * xij[2])
        xij *= 1.0 / length  # the direction d
        s = KE * (length - REST[kind]) + KD * (xij[0] * vij[0] + xij[1] * vij[1] + xij[2] * vij[2])
        xij *= s  # f_s
        f[:, py, px] -= xij
        f[:, qy, qx] += xij
    return f


def substep64(x: np.ndarray, v: np.ndarray, w: np.ndarray, dim: int, collider, gravity: float = GRAVITY) -> None:
    """One substep in place on float64 (3, dim, dim) x and v; w (dim, dim) inverse masses;
    collider None or (centre (3,), radius)."""
    f = forces64(x, v, dim)
    moving = w > 0
    a = f * w
    a[1] += gravity
    a *= moving
    v += a * DT
    x += v * DT * moving  # pinned: v unchanged (a = 0), x unchanged
    if collider is not None:
        centre, radius = collider
        p = x - np.asarray(centre, np.float64)[:, None, None]
        dist = np.sqrt((p * p).sum(0))
        inside = moving & (dist < radius) & (dist > 0)
        if inside.any():
            normal = p[:, inside] / dist[inside]
            x[:, inside] = np.asarray(centre, np.float64)[:, None] + radius * normal
            vn = np.minimum((v[:, inside] * normal).sum(0), 0.0)
            v[:, inside] -= vn * normal


def to_grid(a: np.ndarray, dim: int) -> np.ndarray:
    """(n, 3 or 4) -> float64 (3, dim, dim)."""
    return np.ascontiguousarray(np.asarray(a, np.float64)[:, :3].T.reshape(3, dim, dim))


def from_grid(a: np.ndarray) -> np.ndarray:
    """float64 (3, dim, dim) -> (n, 3)."""
    return a.reshape(3, -1).T.copy()


def advance64(x: np.ndarray, v: np.ndarray, dim: int, substeps: int, collider=None,
              gravity: float = GRAVITY) -> tuple[np.ndarray, np.ndarray]:
    """`substeps` float64 substeps from float32 (n, 4) x (inverse mass in w) and v; returns
    float64 (n, 3) positions and velocities."""
    w = np.asarray(x[:, 3], np.float64).reshape(dim, dim)
    gx, gv = to_grid(x, dim), to_grid(v, dim)
    for _ in range(substeps):
        substep64(gx, gv, w, dim, collider, gravity)
    return from_grid(gx), from_grid(gv)


@functools.lru_cache(maxsize=4)
def _initial(dim: int, collide: bool) -> tuple[np.ndarray, np.ndarray]:
    x, v = flat_state(dim)
    px, pv = advance64(x, v, dim, START_FRAMES * SUBSTEPS, sphere(dim) if collide else None)
    x1, v1 = x.copy(), v.copy()
    x1[:, :3] = px
    v1[:, :3] = pv
    x1.flags.writeable = v1.flags.writeable = False
    return x1, v1


def initial_state(dim: int, collide: bool) -> tuple[np.ndarray, np.ndarray]:
    """A cell's starting state (see the module docstring): float32 (n, 4) x (w: inverse mass) and
    v (w: 0), fresh copies."""
    x, v = _initial(dim, bool(collide))
    return x.copy(), v.copy()


def triangles(dim: int) -> np.ndarray:
    """Two triangles per grid square, (m, 3) uint32, the benchmark's winding."""
    iy, ix = np.divmod(np.arange(dim * dim), dim)
    keep = (ix > 0) & (iy > 0)
    i = np.arange(dim * dim)[keep]
    a, b, c, d = i - dim - 1, i - dim, i, i - 1  # (x-1, y-1), (x, y-1), (x, y), (x-1, y)
    return np.stack([np.stack([a, b, c], 1), np.stack([a, c, d], 1)], 1).reshape(-1, 3).astype(np.uint32)


# ---- XPBD (the `xpbd` variant) ----------------------------------------------------------------
# Macklin, Mueller, Chentanez 2016. Every spring is a distance constraint C = |p_i - p_j| - L0 with
# compliance alpha = 1/k_e; alpha_tilde = alpha / dt^2 = 921.6 (the float32 constant the kernels use
# is that value rounded once). One Gauss-Seidel iteration a substep, so lambda, reset to 0 every
# substep, is 0 when each constraint is projected: dlambda = -C / (w_i + w_j + alpha_tilde), and no
# lambda is stored. No damping (k_d is not used): the constraints are undamped.
ALPHA = 1.0 / KE
ALPHA_TILDE = ALPHA / (DT * DT)
INV_DT = FPS * SUBSTEPS  # 960, exact in float32: v = (p - x) * INV_DT
# The spring families of the grid (DIRECTIONS order) and how many colours each takes: spring
# (ix, iy) -> (ix + dx, iy + dy) gets colour (coordinate mod q) within its family, the coordinate
# being ix for the x-reaching families (and both diagonals), iy for the y-only ones. Two springs of a
# family that share a particle start 1 (structural, shear) or 2 (bend) apart along that coordinate,
# so q = 2 (structural, shear) and q = 4 (bend: starts 2 apart share a particle) separate them.
COLOUR_FAMILIES = ((0, 1, 0, "x", 2), (0, 2, 2, "x", 4), (1, 0, 0, "y", 2), (2, 0, 2, "y", 4),
                   (1, 1, 1, "x", 2), (1, -1, 1, "x", 2))  # (dy, dx, kind, coordinate, q)


@functools.lru_cache(maxsize=8)
def _colouring(dim: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    iy, ix = np.divmod(np.arange(dim * dim), dim)
    pairs, kinds, offsets = [], [], [0]
    for dy, dx, kind, coord, q in COLOUR_FAMILIES:
        valid = (ix + dx >= 0) & (ix + dx < dim) & (iy + dy < dim)
        start = np.flatnonzero(valid)
        along = (ix if coord == "x" else iy)[start]
        for r in range(q):
            s = start[along % q == r]  # ascending start index within the colour
            if not len(s):
                continue  # a colour with no spring (small grids) is dropped, not launched
            pairs.append(np.stack([s, s + dy * dim + dx], 1))
            kinds.append(np.full(len(s), kind, np.uint8))
            offsets.append(offsets[-1] + len(s))
    out = (np.concatenate(pairs).astype(np.int32), np.concatenate(kinds), np.asarray(offsets, np.int64))
    for a in out:
        a.flags.writeable = False
    return out


def colouring(dim: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Every spring once, grouped by colour: (m, 2) int32 pairs (i the spring's start, j = i +
    dy dim + dx), (m,) uint8 kinds, and (colours + 1,) offsets (colour c is pairs[offsets[c]:
    offsets[c + 1]]). Colours in COLOUR_FAMILIES order, residue r = 0 .. q - 1 within each (16 on
    a grid of 5 x 5 and more; empty ones dropped). No two springs of a colour share a particle."""
    return _colouring(dim)


def xpbd_substep64(x: np.ndarray, v: np.ndarray, w: np.ndarray, dim: int, collider,
                   gravity: float = GRAVITY) -> None:
    """One XPBD substep in place on float64 (n, 3) x and v, (n,) inverse masses: predict, the
    colours in order (within one, no particle is touched twice: a vectorised update is exact),
    the sphere's projection of the predicted positions, then v = (p - x) / dt, x = p. A pinned
    particle (w = 0) keeps its x and v."""
    pairs, kinds, offsets = colouring(dim)
    rest = np.asarray(REST, np.float64)[kinds]
    moving = w > 0
    vp = v.copy()
    vp[moving, 1] += gravity * DT
    p = x + vp * DT * moving[:, None]
    for c in range(len(offsets) - 1):
        sl = slice(offsets[c], offsets[c + 1])
        i, j = pairs[sl, 0], pairs[sl, 1]
        d = p[i] - p[j]
        length = np.sqrt((d * d).sum(1))
        dl = -(length - rest[sl]) / (w[i] + w[j] + ALPHA_TILDE)
        s = (dl / length)[:, None] * d
        p[i] += w[i][:, None] * s
        p[j] -= w[j][:, None] * s
    if collider is not None:
        centre, radius = collider
        q = p - np.asarray(centre, np.float64)
        dist = np.sqrt((q * q).sum(1))
        inside = moving & (dist < radius) & (dist > 0)
        p[inside] = np.asarray(centre, np.float64) + radius * q[inside] / dist[inside][:, None]
    v[moving] = (p[moving] - x[moving]) * INV_DT
    x[moving] = p[moving]


def xpbd_advance64(x: np.ndarray, v: np.ndarray, dim: int, substeps: int, collider=None,
                   gravity: float = GRAVITY) -> tuple[np.ndarray, np.ndarray]:
    """`substeps` float64 XPBD substeps from float32 (n, 4) x (inverse mass in w) and v; returns
    float64 (n, 3) positions and velocities."""
    w = np.asarray(x[:, 3], np.float64)
    px, pv = np.asarray(x[:, :3], np.float64).copy(), np.asarray(v[:, :3], np.float64).copy()
    for _ in range(substeps):
        xpbd_substep64(px, pv, w, dim, collider, gravity)
    return px, pv
