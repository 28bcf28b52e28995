"""SPH in NVIDIA Warp, mirroring sph.cl: one step as a density pass then a force + integrate pass
(the model is stated in gpgpu/workloads/sph/model.py). State: wp.vec4 arrays (xyz, w unused on
input; xr and x' carry rho in w). The step's constants are one `Params` struct argument, so one
compiled module serves every N, scene and cell size. Warp exposes no addressable shared memory in
SIMT code: brute force reads its neighbours straight from global memory (L1-cached on CUDA).
The grid-counting build is the shared one (kernels/shared/uniform_grid_warp.py) from the cell ids
grid_cells writes; grid-radix's pairs (radix_keys) are sorted by wp.utils.radix_sort_pairs.
Every gather visits its neighbours in a fixed order and writes its own particle (bit-deterministic
where that order is: not atomic-buckets' slots)."""

# no `from __future__ import annotations`: Warp reads the kernels' types from live annotations

import warp as wp


@wp.struct
class Params:
    n: int
    gx: int
    gy: int
    gz: int
    reach: int
    walls: int
    write_counts: int
    capacity: int
    h: float
    h2: float
    c6: float
    cs: float
    cv: float
    k: float
    rho0: float
    dt: float
    inv_cell: float
    gravity: wp.vec3
    lo: wp.vec3
    hi: wp.vec3
    e: float
    morton: int  # cell ids in Morton order (else row-major)
    mask_x: int  # the bits of a Morton id that are x's, y's and z's
    mask_y: int
    mask_z: int


@wp.func
def xyz(p: wp.vec4):
    return wp.vec3(p[0], p[1], p[2])


@wp.func
def cell_coord(p: float, lo: float, g: int, prm: Params):
    q = wp.max((p - lo) * prm.inv_cell, 0.0)
    return int(wp.min(q, float(g - 1)))


# A cell id is the sum of three axis codes (sph.cl says how): row-major x, y G_x, z G_x G_y;
# Morton the axis's bits deposited at its mask's bits (ids < 2^27: int arithmetic suffices).
@wp.func
def deposit_bits(v: int, mask: int):
    """Bit k of v to the k-th lowest set bit of mask."""
    out = int(0)
    rest = int(v)
    m = int(mask)
    while m != 0:
        if (rest & 1) != 0:
            out = out | (m & (-m))
        rest = rest >> 1
        m = m & (m - 1)
    return out


@wp.func
def axis_code(c: int, mask: int, stride: int, prm: Params):
    if prm.morton != 0:
        return deposit_bits(c, mask)
    return c * stride


@wp.func
def next_code(code: int, mask: int, stride: int, prm: Params):
    """The code of the next cell along an axis (Morton: a masked increment)."""
    if prm.morton != 0:
        return ((code | ~mask) + 1) & mask
    return code + stride


@wp.func
def cell_id(cx: int, cy: int, cz: int, prm: Params):
    return axis_code(cx, prm.mask_x, 1, prm) + axis_code(cy, prm.mask_y, prm.gx, prm) \
        + axis_code(cz, prm.mask_z, prm.gx * prm.gy, prm)


@wp.func
def cell_of(x: wp.vec3, prm: Params):
    return wp.vec3i(cell_coord(x[0], prm.lo[0], prm.gx, prm), cell_coord(x[1], prm.lo[1], prm.gy, prm),
                    cell_coord(x[2], prm.lo[2], prm.gz, prm))


@wp.func
def density_term(d2: float, prm: Params):
    if d2 < prm.h2:
        q = prm.h2 - d2
        return q * q * q
    return 0.0


@wp.func
def wall(p: float, v: float, lo: float, hi: float, e: float):
    if p < lo:
        return wp.vec2(lo, -e * v)
    if p > hi:
        return wp.vec2(hi, -e * v)
    return wp.vec2(p, v)


@wp.func
def finish(i: int, x: wp.vec3, v: wp.vec3, rho: float, fp: wp.vec3, fv: wp.vec3,
           pos_out: wp.array(dtype=wp.vec4), vel_out: wp.array(dtype=wp.vec4), prm: Params):
    a = (prm.cv * fv - prm.cs * fp) / rho + prm.gravity
    v1 = v + prm.dt * a
    x1 = x + prm.dt * v1
    if prm.walls != 0:
        wx = wall(x1[0], v1[0], prm.lo[0], prm.hi[0], prm.e)
        wy = wall(x1[1], v1[1], prm.lo[1], prm.hi[1], prm.e)
        wz = wall(x1[2], v1[2], prm.lo[2], prm.hi[2], prm.e)
        x1 = wp.vec3(wx[0], wy[0], wz[0])
        v1 = wp.vec3(wx[1], wy[1], wz[1])
    pos_out[i] = wp.vec4(x1[0], x1[1], x1[2], rho)
    vel_out[i] = wp.vec4(v1[0], v1[1], v1[2], 0.0)


# ---- brute force --------------------------------------------------------------------------------
@wp.kernel(enable_backward=False)
def density_brute(pos: wp.array(dtype=wp.vec4), xr: wp.array(dtype=wp.vec4), counts: wp.array(dtype=wp.uint32),
                  prm: Params):
    i = wp.tid()
    if i >= prm.n:
        return
    xi = xyz(pos[i])
    rho = float(0.0)
    cnt = int(0)
    for j in range(prm.n):
        d = xyz(pos[j]) - xi
        d2 = wp.dot(d, d)
        if d2 < prm.h2:
            rho = rho + density_term(d2, prm)
            cnt = cnt + 1
    xr[i] = wp.vec4(xi[0], xi[1], xi[2], prm.c6 * rho)
    if prm.write_counts != 0:
        counts[i] = wp.uint32(cnt)


@wp.kernel(enable_backward=False)
def force_brute(xr: wp.array(dtype=wp.vec4), vel: wp.array(dtype=wp.vec4), pos_out: wp.array(dtype=wp.vec4),
                vel_out: wp.array(dtype=wp.vec4), prm: Params):
    i = wp.tid()
    if i >= prm.n:
        return
    own = xr[i]
    xi = xyz(own)
    vi = xyz(vel[i])
    p_i = prm.k * (own[3] - prm.rho0)
    fp = wp.vec3(0.0)
    fv = wp.vec3(0.0)
    for j in range(prm.n):
        o = xr[j]
        d = xyz(o) - xi
        d2 = wp.dot(d, d)
        if d2 < prm.h2 and d2 > 0.0:  # a pair at distance 0 (i itself) adds nothing
            r = wp.sqrt(d2)
            hr = prm.h - r
            p_j = prm.k * (o[3] - prm.rho0)
            fp = fp + ((p_i + p_j) / (2.0 * o[3]) * (hr * hr / r)) * d
            fv = fv + (hr / o[3]) * (xyz(vel[j]) - vi)
    finish(i, xi, vi, own[3], fp, fv, pos_out, vel_out, prm)


# ---- grid-counting --------------------------------------------------------------------------------
@wp.kernel(enable_backward=False)
def grid_cells(pos: wp.array(dtype=wp.vec4), cell_of_p: wp.array(dtype=wp.uint32), prm: Params):
    """Each particle's linear cell id: the input of the shared build."""
    i = wp.tid()
    if i >= prm.n:
        return
    c = cell_of(xyz(pos[i]), prm)
    cell_of_p[i] = wp.uint32(cell_id(c[0], c[1], c[2], prm))


@wp.kernel(enable_backward=False)
def reorder(pos: wp.array(dtype=wp.vec4), vel: wp.array(dtype=wp.vec4), order: wp.array(dtype=wp.uint32),
            sorted_pos: wp.array(dtype=wp.vec4), sorted_vel: wp.array(dtype=wp.vec4), prm: Params):
    k = wp.tid()
    if k >= prm.n:
        return
    i = int(order[k])
    sorted_pos[k] = pos[i]
    sorted_vel[k] = vel[i]


# Work-item k: with `reordered`, the k-th particle in cell order (the state sorted, neighbours at
# their sorted index t); otherwise particle k (neighbours through order[t]). The searched cells in
# (z, y, x) order as runs contiguous in the sorted order, the same order either way.
@wp.kernel(enable_backward=False)
def density_rows(pos: wp.array(dtype=wp.vec4), order: wp.array(dtype=wp.uint32),
                 cell_start: wp.array(dtype=wp.uint32), xr: wp.array(dtype=wp.vec4),
                 counts: wp.array(dtype=wp.uint32), prm: Params, reordered: int):
    k = wp.tid()
    if k >= prm.n:
        return
    xi = xyz(pos[k])
    c = cell_of(xi, prm)
    R = prm.reach
    x0 = wp.max(c[0] - R, 0)
    x1 = wp.min(c[0] + R, prm.gx - 1)
    span = x1 - x0 + 1  # row-major: a row of cells is one run of the sorted order
    if prm.morton != 0:
        span = 1  # Morton: every cell its own run
    rho = float(0.0)
    cnt = int(0)
    y0 = wp.max(c[1] - R, 0)
    z0 = wp.max(c[2] - R, 0)
    sy = prm.gx
    sz = prm.gx * prm.gy
    x_first = axis_code(x0, prm.mask_x, 1, prm)
    y_first = axis_code(y0, prm.mask_y, sy, prm)
    zc = int(axis_code(z0, prm.mask_z, sz, prm))
    for z in range(z0, wp.min(c[2] + R, prm.gz - 1) + 1):
        yc = int(y_first)
        for y in range(y0, wp.min(c[1] + R, prm.gy - 1) + 1):
            xc = int(x_first)
            for x in range(x0, x1 + 1, span):
                first = xc + yc + zc
                for t in range(int(cell_start[first]), int(cell_start[first + span])):
                    j = t
                    if reordered == 0:
                        j = int(order[t])
                    d = xyz(pos[j]) - xi
                    d2 = wp.dot(d, d)
                    if d2 < prm.h2:
                        rho = rho + density_term(d2, prm)
                        cnt = cnt + 1
                xc = next_code(xc, prm.mask_x, 1, prm)
            yc = next_code(yc, prm.mask_y, sy, prm)
        zc = next_code(zc, prm.mask_z, sz, prm)
    xr[k] = wp.vec4(xi[0], xi[1], xi[2], prm.c6 * rho)
    if prm.write_counts != 0:
        me = k
        if reordered != 0:
            me = int(order[k])
        counts[me] = wp.uint32(cnt)


@wp.kernel(enable_backward=False)
def force_rows(xr: wp.array(dtype=wp.vec4), vel: wp.array(dtype=wp.vec4), order: wp.array(dtype=wp.uint32),
               cell_start: wp.array(dtype=wp.uint32), pos_out: wp.array(dtype=wp.vec4),
               vel_out: wp.array(dtype=wp.vec4), prm: Params, reordered: int):
    k = wp.tid()
    if k >= prm.n:
        return
    own = xr[k]
    xi = xyz(own)
    vi = xyz(vel[k])
    p_i = prm.k * (own[3] - prm.rho0)
    c = cell_of(xi, prm)
    R = prm.reach
    x0 = wp.max(c[0] - R, 0)
    x1 = wp.min(c[0] + R, prm.gx - 1)
    span = x1 - x0 + 1  # row-major: a row of cells is one run of the sorted order
    if prm.morton != 0:
        span = 1  # Morton: every cell its own run
    fp = wp.vec3(0.0)
    fv = wp.vec3(0.0)
    y0 = wp.max(c[1] - R, 0)
    z0 = wp.max(c[2] - R, 0)
    sy = prm.gx
    sz = prm.gx * prm.gy
    x_first = axis_code(x0, prm.mask_x, 1, prm)
    y_first = axis_code(y0, prm.mask_y, sy, prm)
    zc = int(axis_code(z0, prm.mask_z, sz, prm))
    for z in range(z0, wp.min(c[2] + R, prm.gz - 1) + 1):
        yc = int(y_first)
        for y in range(y0, wp.min(c[1] + R, prm.gy - 1) + 1):
            xc = int(x_first)
            for x in range(x0, x1 + 1, span):
                first = xc + yc + zc
                for t in range(int(cell_start[first]), int(cell_start[first + span])):
                    j = t
                    if reordered == 0:
                        j = int(order[t])
                    o = xr[j]
                    d = xyz(o) - xi
                    d2 = wp.dot(d, d)
                    if d2 < prm.h2 and d2 > 0.0:
                        r = wp.sqrt(d2)
                        hr = prm.h - r
                        p_j = prm.k * (o[3] - prm.rho0)
                        fp = fp + ((p_i + p_j) / (2.0 * o[3]) * (hr * hr / r)) * d
                        fv = fv + (hr / o[3]) * (xyz(vel[j]) - vi)
                xc = next_code(xc, prm.mask_x, 1, prm)
            yc = next_code(yc, prm.mask_y, sy, prm)
        zc = next_code(zc, prm.mask_z, sz, prm)
    me = k
    if reordered != 0:
        me = int(order[k])
    finish(me, xi, vi, own[3], fp, fv, pos_out, vel_out, prm)


# ---- atomic-buckets -------------------------------------------------------------------------------
@wp.kernel(enable_backward=False)
def bin_atomic(pos: wp.array(dtype=wp.vec4), count: wp.array(dtype=wp.uint32), items: wp.array(dtype=wp.uint32),
               overflow: wp.array(dtype=wp.uint32), prm: Params):
    i = wp.tid()
    if i >= prm.n:
        return
    c = cell_of(xyz(pos[i]), prm)
    cid = cell_id(c[0], c[1], c[2], prm)
    slot = int(wp.atomic_add(count, cid, wp.uint32(1)))
    if slot < prm.capacity:
        items[cid * prm.capacity + slot] = wp.uint32(i)
    else:
        wp.atomic_add(overflow, 0, wp.uint32(1))  # reported by the check: never a silent drop


@wp.kernel(enable_backward=False)
def density_buckets(pos: wp.array(dtype=wp.vec4), count: wp.array(dtype=wp.uint32),
                    items: wp.array(dtype=wp.uint32), xr: wp.array(dtype=wp.vec4),
                    counts: wp.array(dtype=wp.uint32), prm: Params):
    i = wp.tid()
    if i >= prm.n:
        return
    xi = xyz(pos[i])
    c = cell_of(xi, prm)
    R = prm.reach
    rho = float(0.0)
    cnt = int(0)
    for z in range(wp.max(c[2] - R, 0), wp.min(c[2] + R, prm.gz - 1) + 1):
        for y in range(wp.max(c[1] - R, 0), wp.min(c[1] + R, prm.gy - 1) + 1):
            for x in range(wp.max(c[0] - R, 0), wp.min(c[0] + R, prm.gx - 1) + 1):
                cid = cell_id(x, y, z, prm)
                m = wp.min(int(count[cid]), prm.capacity)
                for s in range(m):
                    j = int(items[cid * prm.capacity + s])
                    d = xyz(pos[j]) - xi
                    d2 = wp.dot(d, d)
                    if d2 < prm.h2:
                        rho = rho + density_term(d2, prm)
                        cnt = cnt + 1
    xr[i] = wp.vec4(xi[0], xi[1], xi[2], prm.c6 * rho)
    if prm.write_counts != 0:
        counts[i] = wp.uint32(cnt)


@wp.kernel(enable_backward=False)
def force_buckets(xr: wp.array(dtype=wp.vec4), vel: wp.array(dtype=wp.vec4), count: wp.array(dtype=wp.uint32),
                  items: wp.array(dtype=wp.uint32), pos_out: wp.array(dtype=wp.vec4),
                  vel_out: wp.array(dtype=wp.vec4), prm: Params):
    i = wp.tid()
    if i >= prm.n:
        return
    own = xr[i]
    xi = xyz(own)
    vi = xyz(vel[i])
    p_i = prm.k * (own[3] - prm.rho0)
    c = cell_of(xi, prm)
    R = prm.reach
    fp = wp.vec3(0.0)
    fv = wp.vec3(0.0)
    for z in range(wp.max(c[2] - R, 0), wp.min(c[2] + R, prm.gz - 1) + 1):
        for y in range(wp.max(c[1] - R, 0), wp.min(c[1] + R, prm.gy - 1) + 1):
            for x in range(wp.max(c[0] - R, 0), wp.min(c[0] + R, prm.gx - 1) + 1):
                cid = cell_id(x, y, z, prm)
                m = wp.min(int(count[cid]), prm.capacity)
                for s in range(m):
                    j = int(items[cid * prm.capacity + s])
                    o = xr[j]
                    d = xyz(o) - xi
                    d2 = wp.dot(d, d)
                    if d2 < prm.h2 and d2 > 0.0:  # a pair at distance 0 (i itself) adds nothing
                        r = wp.sqrt(d2)
                        hr = prm.h - r
                        p_j = prm.k * (o[3] - prm.rho0)
                        fp = fp + ((p_i + p_j) / (2.0 * o[3]) * (hr * hr / r)) * d
                        fv = fv + (hr / o[3]) * (xyz(vel[j]) - vi)
    finish(i, xi, vi, own[3], fp, fv, pos_out, vel_out, prm)


# ---- grid-radix: wp.utils.radix_sort_pairs over (cell id, index) pairs ----------------------------
@wp.kernel(enable_backward=False)
def radix_keys(pos: wp.array(dtype=wp.vec4), keys: wp.array(dtype=wp.uint32), values: wp.array(dtype=wp.uint32),
               prm: Params):
    """The sort's input: each particle's cell id and its index."""
    i = wp.tid()
    if i >= prm.n:
        return
    c = cell_of(xyz(pos[i]), prm)
    keys[i] = wp.uint32(cell_id(c[0], c[1], c[2], prm))
    values[i] = wp.uint32(i)


@wp.kernel(enable_backward=False)
def radix_cell_start(keys: wp.array(dtype=wp.uint32), cell_start: wp.array(dtype=wp.uint32), n: int, cells: int):
    """cell_start[c] = the first sorted position whose key is >= c (cells + 1 entries, the last n):
    a binary search per cell."""
    c = wp.tid()
    if c > cells:
        return
    lo = int(0)
    hi = n
    while lo < hi:
        mid = lo + (hi - lo) // 2
        if int(keys[mid]) < c:
            lo = mid + 1
        else:
            hi = mid
    cell_start[c] = wp.uint32(lo)
