"""Mass-spring cloth (Warp's benchmark_cloth) in NVIDIA Warp: the twin of cloth.cl.

Kernel factories (`functools.cache`d, one Warp module each via module="unique") capture what is
swept as compile-time constants: the state layout (aos: a wp.vec4 per particle; soa: four rows of
n floats in one flat array), the collider, fused or split, and whether integrate clears the forces
(the scatter's accumulator). The model's float32 constants travel in a `Model` struct argument,
exactly the values the reference uses. Forces are a flat float array indexed like the state
(4 i + c, or c n + i) so the scatter can add to each component with wp.atomic_add.

- springs_scatter: per spring, f_s added to both ends with wp.atomic_add (benchmark_cloth_warp's
  own formulation: there wp.atomic_sub / atomic_add on wp.vec3 forces).
- integrate: per particle, the Euler step from (x, v, f).
- gather_csr: per particle over the CSR adjacency (row offsets, neighbours, rest lengths).
- stencil: per particle on the grid, the 12 neighbours implicit in (x, y), a 2-D launch (Warp
  linearises it row by row: its blocks are runs of block_dim particles along x, not 2-D tiles).
- xpbd_predict, xpbd_colour (one launch per colour: dim = the colour's spring count, its first
  spring as `begin`), xpbd_velocity: the XPBD substep of cloth.cl's xpbd_* kernels.
Warp has no addressable shared memory in SIMT kernels, so the local-tile stencil has no twin here.
"""

# no `from __future__ import annotations`: Warp reads the closures' types from live annotations

import functools

import warp as wp


@wp.struct
class Model:
    ke: wp.float32
    kd: wp.float32
    dt: wp.float32
    gravity: wp.float32
    rest_struct: wp.float32
    rest_shear: wp.float32
    rest_bend: wp.float32
    centre: wp.vec3
    radius: wp.float32
    dim: wp.int32
    n: wp.int32
    m: wp.int32
    alpha_tilde: wp.float32  # xpbd: compliance 1/k_e over dt^2
    inv_dt: wp.float32  # xpbd: 960, exact


@wp.func
def load_aos(a: wp.array[wp.vec4], i: int, n: int):
    return a[i]


@wp.func
def load_soa(a: wp.array[wp.float32], i: int, n: int):
    return wp.vec4(a[i], a[n + i], a[2 * n + i], a[3 * n + i])


@wp.func
def store_aos(a: wp.array[wp.vec4], i: int, n: int, value: wp.vec4):
    a[i] = value


@wp.func
def store_soa(a: wp.array[wp.float32], i: int, n: int, value: wp.vec4):
    a[i] = value[0]
    a[n + i] = value[1]
    a[2 * n + i] = value[2]
    a[3 * n + i] = value[3]


@wp.func
def component_aos(i: int, c: int, n: int):
    return 4 * i + c


@wp.func
def component_soa(i: int, c: int, n: int):
    return c * n + i


@wp.func
def spring_force(xi: wp.vec4, vi: wp.vec4, xj: wp.vec4, vj: wp.vec4, rest: wp.float32, p: Model):
    """f_s of the spring (i, j) as seen from i (i's force gets -f_s): the operation order of cloth.cl."""
    dx = xi[0] - xj[0]
    dy = xi[1] - xj[1]
    dz = xi[2] - xj[2]
    ux = vi[0] - vj[0]
    uy = vi[1] - vj[1]
    uz = vi[2] - vj[2]
    length = wp.sqrt(dx * dx + dy * dy + dz * dz)
    inv = 1.0 / length
    dx = dx * inv
    dy = dy * inv
    dz = dz * inv
    s = p.ke * (length - rest) + p.kd * (dx * ux + dy * uy + dz * uz)
    return wp.vec3(dx * s, dy * s, dz * s)


@functools.cache
def advance_func(collide: bool):
    @wp.func
    def advance(x: wp.vec4, v: wp.vec4, f: wp.vec3, p: Model):
        """(x', v'): semi-implicit Euler for a moving particle, then the sphere; a pinned one as it was."""
        w = x[3]
        px = x[0]
        py = x[1]
        pz = x[2]
        vx = v[0]
        vy = v[1]
        vz = v[2]
        if w > 0.0:
            vx = vx + (f[0] * w) * p.dt
            vy = vy + (f[1] * w + p.gravity) * p.dt
            vz = vz + (f[2] * w) * p.dt
            px = px + vx * p.dt
            py = py + vy * p.dt
            pz = pz + vz * p.dt
            if wp.static(collide):
                qx = px - p.centre[0]
                qy = py - p.centre[1]
                qz = pz - p.centre[2]
                dist = wp.sqrt(qx * qx + qy * qy + qz * qz)
                if dist < p.radius and dist > 0.0:
                    inv = 1.0 / dist
                    nx = qx * inv
                    ny = qy * inv
                    nz = qz * inv
                    px = p.centre[0] + nx * p.radius
                    py = p.centre[1] + ny * p.radius
                    pz = p.centre[2] + nz * p.radius
                    vn = wp.min(vx * nx + vy * ny + vz * nz, 0.0)  # the inward part only
                    vx = vx - nx * vn
                    vy = vy - ny * vn
                    vz = vz - nz * vn
        return wp.vec4(px, py, pz, w), wp.vec4(vx, vy, vz, v[3])

    return advance


@functools.cache
def kernels(soa: bool, collide: bool, fused: bool, clear: bool):
    """The four kernels for one layout, collider and form. All take (..., f, Model) alike."""
    State = wp.array[wp.float32] if soa else wp.array[wp.vec4]
    load = load_soa if soa else load_aos
    store = store_soa if soa else store_aos
    component = component_soa if soa else component_aos
    advance = advance_func(collide)

    @wp.func
    def finish(i: int, xi: wp.vec4, vi: wp.vec4, force: wp.vec3, x_out: State, v_out: State,
               f: wp.array[wp.float32], p: Model):
        if wp.static(fused):
            x1, v1 = advance(xi, vi, force, p)
            store(x_out, i, p.n, x1)
            store(v_out, i, p.n, v1)
        else:
            f[component(i, 0, p.n)] = force[0]
            f[component(i, 1, p.n)] = force[1]
            f[component(i, 2, p.n)] = force[2]
            f[component(i, 3, p.n)] = 0.0

    @wp.func
    def neighbour(x: State, v: State, xi: wp.vec4, vi: wp.vec4, ix: int, iy: int, dx: int, dy: int,
                  rest: wp.float32, p: Model, force: wp.vec3):
        jx = ix + dx
        jy = iy + dy
        out = force
        if jx >= 0 and jx < p.dim and jy >= 0 and jy < p.dim:
            j = jy * p.dim + jx
            out = force - spring_force(xi, vi, load(x, j, p.n), load(v, j, p.n), rest, p)
        return out

    @wp.kernel(module="unique", enable_backward=False)
    def springs_scatter(x: State, v: State, springs: wp.array[wp.int32], rest: wp.array[wp.float32],
                        f: wp.array[wp.float32], p: Model):
        s = wp.tid()
        i = springs[2 * s]
        j = springs[2 * s + 1]
        fs = spring_force(load(x, i, p.n), load(v, i, p.n), load(x, j, p.n), load(v, j, p.n), rest[s], p)
        wp.atomic_add(f, component(i, 0, p.n), -fs[0])
        wp.atomic_add(f, component(i, 1, p.n), -fs[1])
        wp.atomic_add(f, component(i, 2, p.n), -fs[2])
        wp.atomic_add(f, component(j, 0, p.n), fs[0])
        wp.atomic_add(f, component(j, 1, p.n), fs[1])
        wp.atomic_add(f, component(j, 2, p.n), fs[2])

    @wp.kernel(module="unique", enable_backward=False)
    def integrate(x: State, v: State, f: wp.array[wp.float32], x_out: State, v_out: State, p: Model):
        i = wp.tid()
        force = wp.vec3(f[component(i, 0, p.n)], f[component(i, 1, p.n)], f[component(i, 2, p.n)])
        x1, v1 = advance(load(x, i, p.n), load(v, i, p.n), force, p)
        if wp.static(clear):
            f[component(i, 0, p.n)] = 0.0
            f[component(i, 1, p.n)] = 0.0
            f[component(i, 2, p.n)] = 0.0
        store(x_out, i, p.n, x1)
        store(v_out, i, p.n, v1)

    @wp.kernel(module="unique", enable_backward=False)
    def gather_csr(x: State, v: State, rows: wp.array[wp.int32], cols: wp.array[wp.int32],
                   rest: wp.array[wp.float32], x_out: State, v_out: State, f: wp.array[wp.float32], p: Model):
        i = wp.tid()
        xi = load(x, i, p.n)
        vi = load(v, i, p.n)
        force = wp.vec3(0.0)
        for k in range(rows[i], rows[i + 1]):
            j = cols[k]
            force = force - spring_force(xi, vi, load(x, j, p.n), load(v, j, p.n), rest[k], p)
        finish(i, xi, vi, force, x_out, v_out, f, p)

    @wp.kernel(module="unique", enable_backward=False)
    def stencil(x: State, v: State, x_out: State, v_out: State, f: wp.array[wp.float32], p: Model):
        iy, ix = wp.tid()
        i = iy * p.dim + ix
        xi = load(x, i, p.n)
        vi = load(v, i, p.n)
        force = wp.vec3(0.0)
        # the 12 neighbours in ascending index (model.OFFSETS), as gather_csr sums them
        force = neighbour(x, v, xi, vi, ix, iy, 0, -2, p.rest_bend, p, force)
        force = neighbour(x, v, xi, vi, ix, iy, -1, -1, p.rest_shear, p, force)
        force = neighbour(x, v, xi, vi, ix, iy, 0, -1, p.rest_struct, p, force)
        force = neighbour(x, v, xi, vi, ix, iy, 1, -1, p.rest_shear, p, force)
        force = neighbour(x, v, xi, vi, ix, iy, -2, 0, p.rest_bend, p, force)
        force = neighbour(x, v, xi, vi, ix, iy, -1, 0, p.rest_struct, p, force)
        force = neighbour(x, v, xi, vi, ix, iy, 1, 0, p.rest_struct, p, force)
        force = neighbour(x, v, xi, vi, ix, iy, 2, 0, p.rest_bend, p, force)
        force = neighbour(x, v, xi, vi, ix, iy, -1, 1, p.rest_shear, p, force)
        force = neighbour(x, v, xi, vi, ix, iy, 0, 1, p.rest_struct, p, force)
        force = neighbour(x, v, xi, vi, ix, iy, 1, 1, p.rest_shear, p, force)
        force = neighbour(x, v, xi, vi, ix, iy, 0, 2, p.rest_bend, p, force)
        finish(i, xi, vi, force, x_out, v_out, f, p)

    # ---- XPBD (cloth.cl's xpbd_* kernels, the same operation order) ----
    @wp.kernel(module="unique", enable_backward=False)
    def xpbd_predict(x: State, v: State, p_out: State, p: Model):
        i = wp.tid()
        xi = load(x, i, p.n)
        vi = load(v, i, p.n)
        out = xi
        if xi[3] > 0.0:
            vy = vi[1] + p.gravity * p.dt
            out = wp.vec4(xi[0] + vi[0] * p.dt, xi[1] + vy * p.dt, xi[2] + vi[2] * p.dt, xi[3])
        store(p_out, i, p.n, out)

    @wp.kernel(module="unique", enable_backward=False)
    def xpbd_colour(q: State, springs: wp.array[wp.int32], rest: wp.array[wp.float32], begin: int, p: Model):
        s = wp.tid() + begin
        i = springs[2 * s]
        j = springs[2 * s + 1]
        pi = load(q, i, p.n)
        pj = load(q, j, p.n)
        dx = pi[0] - pj[0]
        dy = pi[1] - pj[1]
        dz = pi[2] - pj[2]
        length = wp.sqrt(dx * dx + dy * dy + dz * dz)
        if length > 0.0:  # coincident ends: no direction (never on this cloth)
            dl = -(length - rest[s]) / ((pi[3] + pj[3]) + p.alpha_tilde)
            k = dl / length
            if pi[3] > 0.0:
                a = pi[3] * k
                store(q, i, p.n, wp.vec4(pi[0] + a * dx, pi[1] + a * dy, pi[2] + a * dz, pi[3]))
            if pj[3] > 0.0:
                b = pj[3] * k
                store(q, j, p.n, wp.vec4(pj[0] - b * dx, pj[1] - b * dy, pj[2] - b * dz, pj[3]))

    @wp.kernel(module="unique", enable_backward=False)
    def xpbd_velocity(x: State, v: State, q: State, v_out: State, p: Model):
        i = wp.tid()
        xi = load(x, i, p.n)
        vi = load(v, i, p.n)
        pi = load(q, i, p.n)
        out = vi
        if xi[3] > 0.0:
            px = pi[0]
            py = pi[1]
            pz = pi[2]
            if wp.static(collide):
                qx = px - p.centre[0]
                qy = py - p.centre[1]
                qz = pz - p.centre[2]
                dist = wp.sqrt(qx * qx + qy * qy + qz * qz)
                if dist < p.radius and dist > 0.0:
                    inv = 1.0 / dist
                    px = p.centre[0] + (qx * inv) * p.radius
                    py = p.centre[1] + (qy * inv) * p.radius
                    pz = p.centre[2] + (qz * inv) * p.radius
                    store(q, i, p.n, wp.vec4(px, py, pz, pi[3]))
            out = wp.vec4((px - xi[0]) * p.inv_dt, (py - xi[1]) * p.inv_dt, (pz - xi[2]) * p.inv_dt, vi[3])
        store(v_out, i, p.n, out)

    return {"springs_scatter": springs_scatter, "integrate": integrate, "gather_csr": gather_csr,
            "stencil": stencil, "xpbd_predict": xpbd_predict, "xpbd_colour": xpbd_colour,
            "xpbd_velocity": xpbd_velocity}
