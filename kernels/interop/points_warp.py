"""The particle pipeline's simulation step in Warp, the arithmetic of points.cl: free fall in the
box [-1, 1]^3 with bouncing walls, one thread a particle, in place, on wp.vec4 positions (w = 1:
what the GL vertex buffer takes as they lie)."""

# no `from __future__ import annotations`: Warp reads the kernels' types from live annotations

import warp as wp


@wp.func
def bounce(p: float, v: float, restitution: float) -> wp.vec2:
    """A wall reflects the coordinate back inside and the normal velocity, scaled."""
    if p < -1.0:
        return wp.vec2(-2.0 - p, -v * restitution)
    if p > 1.0:
        return wp.vec2(2.0 - p, -v * restitution)
    return wp.vec2(p, v)


@wp.kernel
def fall(pos: wp.array(dtype=wp.vec4), vel: wp.array(dtype=wp.vec4), dt: float, gravity: float,
         restitution: float):
    i = wp.tid()
    p = pos[i]
    v = vel[i]
    vy = v[1] - gravity * dt
    x = bounce(p[0] + v[0] * dt, v[0], restitution)
    y = bounce(p[1] + vy * dt, vy, restitution)
    z = bounce(p[2] + v[2] * dt, v[2], restitution)
    pos[i] = wp.vec4(x[0], y[0], z[0], p[3])
    vel[i] = wp.vec4(x[1], y[1], z[1], v[3])
