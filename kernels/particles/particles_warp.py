"""Particles in NVIDIA Warp, mirroring particles.cl: one DEM step (the model is stated in
gpgpu/workloads/particles/__init__.py).

One module of generic kernels, each overloaded for the two layouts: wp.array(dtype=wp.vec4)
(aos: position / velocity in xyz, w unused; 16-byte loads on CUDA) and wp.array(dtype=float)
(soa: x, y, z planes of n floats); `load` / `store` are overloaded the same way. The step's
constants are one `Params` struct argument (the CUDA sample's SimParams), so one compiled module
serves every N and every constant set. Warp exposes no addressable shared memory in SIMT code:
brute-force reads its neighbours straight from global memory (L1-cached on CUDA) rather than
from staged tiles.

Every gather visits its neighbours in a fixed order and writes its own particle (bit-deterministic
where that order is: not atomic-cells' slots). The sorted grid's build is the shared one
(kernels/shared/uniform_grid_warp.py) from the cell ids grid_cells writes.
"""

# no `from __future__ import annotations`: Warp reads the kernels' types from live annotations

from typing import Any

import warp as wp


@wp.struct
class Params:
    n: int
    grid: int
    capacity: int
    write_counts: int
    walls: int
    collider: int
    dt: float
    radius: float
    diam: float
    diam2: float
    inv_diam: float
    half_g: float
    limit: float
    drag: float
    spring: float
    damping: float
    shear: float
    restitution: float
    col_r: float
    gravity: wp.vec3
    wind: wp.vec3
    centre: wp.vec3


LAYOUTS = {"aos": wp.vec4, "soa": float}


# ---- layouts ------------------------------------------------------------------------------------
@wp.func
def load(a: wp.array(dtype=wp.vec4), i: int, n: int):
    q = a[i]
    return wp.vec3(q[0], q[1], q[2])


@wp.func
def load(a: wp.array(dtype=float), i: int, n: int):  # noqa: F811 (an overload for the soa layout)
    return wp.vec3(a[i], a[n + i], a[2 * n + i])


@wp.func
def store(a: wp.array(dtype=wp.vec4), i: int, n: int, x: wp.vec3):
    a[i] = wp.vec4(x[0], x[1], x[2], 0.0)


@wp.func
def store(a: wp.array(dtype=float), i: int, n: int, x: wp.vec3):  # noqa: F811
    a[i] = x[0]
    a[n + i] = x[1]
    a[2 * n + i] = x[2]


# ---- the model ----------------------------------------------------------------------------------
@wp.func
def cell_coord(p: float, prm: Params):
    return wp.clamp(int(wp.floor((p + 1.0) * prm.half_g)), 0, prm.grid - 1)


@wp.func
def cell_id(cx: int, cy: int, cz: int, grid: int):
    return (cz * grid + cy) * grid + cx


@wp.func
def near(d2: float, prm: Params):
    """A contact: 0 < |d|^2 < (2r)^2 (a pair at distance 0, i itself, has no normal and no force)."""
    return d2 < prm.diam2 and d2 > 0.0


@wp.func
def touch(d: wp.vec3, d2: float, vrel: wp.vec3, prm: Params):
    """The force on i from j once they touch: d = x_j - x_i, v_rel = v_j - v_i."""
    dist = wp.sqrt(d2)
    nrm = d / dist
    delta = prm.diam - dist
    vt = vrel - wp.dot(vrel, nrm) * nrm
    # damping and shear scale with the overlap fraction: continuous at first touch
    return (delta * prm.inv_diam) * (prm.damping * vrel + prm.shear * vt) - (prm.spring * delta) * nrm


@wp.func
def visit(pos: Any, vel: Any, j: int, xi: wp.vec3, vi: wp.vec3, prm: Params):
    """Neighbour j: the distance test on its position, its velocity read only on contact (most
    candidates of a grid walk are not one). Returns (force, 1) or (0, 0)."""
    d = load(pos, j, prm.n) - xi
    d2 = wp.dot(d, d)
    f = wp.vec3(0.0)
    hit = int(0)
    if near(d2, prm):
        f = touch(d, d2, load(vel, j, prm.n) - vi, prm)
        hit = 1
    return f, hit


@wp.func
def wall(p: float, v: float, prm: Params):
    q = p
    u = v
    if p > prm.limit:
        q = prm.limit
        u = -prm.restitution * v
    elif p < -prm.limit:
        q = -prm.limit
        u = -prm.restitution * v
    return q, u


@wp.func
def integrate(xi: wp.vec3, vi: wp.vec3, f: wp.vec3, prm: Params):
    """Semi-implicit Euler from the input state, then the walls, then the collider."""
    v = vi + prm.dt * (prm.gravity + prm.drag * (prm.wind - vi) + f)
    x = xi + prm.dt * v
    if prm.walls != 0:
        x0, v0 = wall(x[0], v[0], prm)
        x1, v1 = wall(x[1], v[1], prm)
        x2, v2 = wall(x[2], v[2], prm)
        x = wp.vec3(x0, x1, x2)
        v = wp.vec3(v0, v1, v2)
    if prm.collider != 0:
        dc = x - prm.centre
        dist = wp.sqrt(wp.dot(dc, dc))
        if dist < prm.col_r and dist > 0.0:
            nrm = dc / dist
            x = prm.centre + nrm * prm.col_r
            vn = wp.dot(v, nrm)
            if vn < 0.0:  # reflect only what moves inward
                v = v - ((1.0 + prm.restitution) * vn) * nrm
    return x, v


@wp.func
def finish(i: int, xi: wp.vec3, vi: wp.vec3, f: wp.vec3, k: int, pos_out: Any, vel_out: Any,
           counts: wp.array(dtype=wp.uint32), prm: Params):
    x, v = integrate(xi, vi, f, prm)
    store(pos_out, i, prm.n, x)
    store(vel_out, i, prm.n, v)
    if prm.write_counts != 0:
        counts[i] = wp.uint32(k)


# ---- brute force --------------------------------------------------------------------------------
@wp.kernel(enable_backward=False)
def collide_brute(pos: Any, vel: Any, pos_out: Any, vel_out: Any, counts: wp.array(dtype=wp.uint32),
                  prm: Params):
    i = wp.tid()
    if i >= prm.n:
        return
    xi = load(pos, i, prm.n)
    vi = load(vel, i, prm.n)
    f = wp.vec3(0.0)
    k = int(0)
    for j in range(prm.n):
        df, hit = visit(pos, vel, j, xi, vi, prm)
        f = f + df
        k = k + hit
    finish(i, xi, vi, f, k, pos_out, vel_out, counts, prm)


# ---- atomic cell lists --------------------------------------------------------------------------
@wp.kernel(enable_backward=False)
def bin_atomic(pos: Any, count: wp.array(dtype=wp.uint32), items: wp.array(dtype=wp.uint32),
               overflow: wp.array(dtype=wp.uint32), prm: Params):
    i = wp.tid()
    if i >= prm.n:
        return
    x = load(pos, i, prm.n)
    c = cell_id(cell_coord(x[0], prm), cell_coord(x[1], prm), cell_coord(x[2], prm), prm.grid)
    slot = int(wp.atomic_add(count, c, wp.uint32(1)))
    if slot < prm.capacity:
        items[c * prm.capacity + slot] = wp.uint32(i)
    else:
        wp.atomic_add(overflow, 0, wp.uint32(1))  # reported by the check: never a silent drop


@wp.kernel(enable_backward=False)
def collide_cells(pos: Any, vel: Any, pos_out: Any, vel_out: Any, counts: wp.array(dtype=wp.uint32),
                  count: wp.array(dtype=wp.uint32), items: wp.array(dtype=wp.uint32), prm: Params):
    i = wp.tid()
    if i >= prm.n:
        return
    xi = load(pos, i, prm.n)
    vi = load(vel, i, prm.n)
    cx, cy, cz = cell_coord(xi[0], prm), cell_coord(xi[1], prm), cell_coord(xi[2], prm)
    g = prm.grid
    f = wp.vec3(0.0)
    k = int(0)
    for z in range(wp.max(cz - 1, 0), wp.min(cz + 1, g - 1) + 1):
        for y in range(wp.max(cy - 1, 0), wp.min(cy + 1, g - 1) + 1):
            for x in range(wp.max(cx - 1, 0), wp.min(cx + 1, g - 1) + 1):
                c = cell_id(x, y, z, g)
                m = wp.min(int(count[c]), prm.capacity)
                for s in range(m):
                    j = int(items[c * prm.capacity + s])
                    df, hit = visit(pos, vel, j, xi, vi, prm)
                    f = f + df
                    k = k + hit
    finish(i, xi, vi, f, k, pos_out, vel_out, counts, prm)


# ---- sorted grid: the build (the shared stable counting sort, kernels/shared/uniform_grid_warp.py)
@wp.kernel(enable_backward=False)
def grid_cells(pos: Any, cell_of: wp.array(dtype=wp.uint32), prm: Params):
    """Each particle's linear cell id: the input of the shared build."""
    i = wp.tid()
    if i >= prm.n:
        return
    x = load(pos, i, prm.n)
    cell_of[i] = wp.uint32(cell_id(cell_coord(x[0], prm), cell_coord(x[1], prm), cell_coord(x[2], prm), prm.grid))


# ---- sorted grid: the gather -------------------------------------------------------------------
@wp.kernel(enable_backward=False)
def reorder(pos: Any, vel: Any, order: wp.array(dtype=wp.uint32), sorted_pos: Any, sorted_vel: Any,
            prm: Params):
    k = wp.tid()
    if k >= prm.n:
        return
    i = int(order[k])
    store(sorted_pos, k, prm.n, load(pos, i, prm.n))
    store(sorted_vel, k, prm.n, load(vel, i, prm.n))


@wp.kernel(enable_backward=False)
def collide_sorted(pos: Any, vel: Any, pos_out: Any, vel_out: Any, counts: wp.array(dtype=wp.uint32),
                   order: wp.array(dtype=wp.uint32), cell_start: wp.array(dtype=wp.uint32), prm: Params,
                   reordered: int):
    """Thread k: with `reordered`, the k-th particle in sorted order (pos / vel are the sorted
    copies); otherwise particle k, its neighbours through order[]. The 27 cells as 9 rows (dz, dy)
    of cells x-1..x+1, each contiguous in sorted order, in the same order either way."""
    k = wp.tid()
    if k >= prm.n:
        return
    xi = load(pos, k, prm.n)
    vi = load(vel, k, prm.n)
    cx, cy, cz = cell_coord(xi[0], prm), cell_coord(xi[1], prm), cell_coord(xi[2], prm)
    g = prm.grid
    x0, x1 = wp.max(cx - 1, 0), wp.min(cx + 1, g - 1)
    f = wp.vec3(0.0)
    cnt = int(0)
    for z in range(wp.max(cz - 1, 0), wp.min(cz + 1, g - 1) + 1):
        for y in range(wp.max(cy - 1, 0), wp.min(cy + 1, g - 1) + 1):
            row = (z * g + y) * g
            b = int(cell_start[row + x0])
            e = int(cell_start[row + x1 + 1])
            for t in range(b, e):
                j = t
                if reordered == 0:
                    j = int(order[t])
                df, hit = visit(pos, vel, j, xi, vi, prm)
                f = f + df
                cnt = cnt + hit
    me = k
    if reordered != 0:
        me = int(order[k])
    finish(me, xi, vi, f, cnt, pos_out, vel_out, counts, prm)


# ---- the layouts' overloads --------------------------------------------------------------------
def _overload_layouts() -> None:
    for T in LAYOUTS.values():
        state = wp.array(dtype=T)
        for kernel in (collide_brute, collide_cells, collide_sorted):
            wp.overload(kernel, {"pos": state, "vel": state, "pos_out": state, "vel_out": state})
        wp.overload(bin_atomic, {"pos": state})
        wp.overload(grid_cells, {"pos": state})
        wp.overload(reorder, {"pos": state, "vel": state, "sorted_pos": state, "sorted_vel": state})


_overload_layouts()
