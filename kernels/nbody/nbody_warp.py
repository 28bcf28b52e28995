"""All-pairs softened gravity, one semi-implicit Euler step, in NVIDIA Warp: the twin of nbody.cl.

Kernel factories (`functools.cache`d, one Warp module each via module="unique") capture what is
swept as compile-time constants: the tile (local_size bodies), the block_dim the launch really uses
(1 on Warp's CPU device), the bodies per thread, the unroll and the rsqrt; n is an argument.

- naive: SIMT, every source body straight from global memory.
- tiled: Warp's tile API, as its example_tile_nbody.py does: the block wp.tile_load's `tile`
  bodies into shared memory (zeros past the end: massless bodies at the origin, whose terms are
  exactly zero) and every thread gathers the tile element by element. Warp has no addressable
  shared memory in SIMT code; the tile is how a block shares loads. With bodies > 1 each thread
  integrates that many bodies (rows of a matrix in registers), each staged body used that many
  times; with unroll > 0 the tile loop runs `unroll` interactions per trip.

rsqrt: Warp has no rsqrt builtin and compiles 1/sqrt as a correctly rounded square root and divide
(fast_math is off); the "builtin" path is a native snippet calling CUDA's rsqrtf (2 ulp, the SFU)
on CUDA and 1/sqrt on the CPU; "newton" is the bit-trick seed and two Newton steps of nbody.cl.
"""

# no `from __future__ import annotations`: Warp reads the closures' types from live annotations

import functools

import warp as wp

RSQRT_BUILTIN = """
#if defined(__CUDA_ARCH__)
return rsqrtf(x);
#else
return 1.0f / wp::sqrt(x);
#endif
"""

# Lomont's seed, two Newton steps and a correction y + y (1/2 - x/2 y^2): 1.2 ulp, multiply-adds only.
RSQRT_NEWTON = """
union { float f; int i; } seed;
seed.f = x;
seed.i = 0x5f375a86 - (seed.i >> 1);
float h = 0.5f * x;
float y = seed.f;
y = y * (1.5f - h * y * y);
y = y * (1.5f - h * y * y);
return y + y * (0.5f - h * y * y);
"""


@wp.func_native(RSQRT_BUILTIN)
def rsqrt_builtin(x: wp.float32) -> wp.float32: ...


@wp.func_native(RSQRT_NEWTON)
def rsqrt_newton(x: wp.float32) -> wp.float32: ...


RSQRT = {"builtin": rsqrt_builtin, "newton": rsqrt_newton}


@functools.cache
def kernels(softening2: float, dt: float, rsqrt: str):
    """The interaction and the integration for one rsqrt, as Warp functions."""
    inv_sqrt = RSQRT[rsqrt]
    eps2 = wp.float32(softening2)
    step = wp.float32(dt)

    @wp.func
    def interact(p: wp.vec4, q: wp.vec4, a: wp.vec3):
        rx = q[0] - p[0]
        ry = q[1] - p[1]
        rz = q[2] - p[2]
        d2 = eps2 + rx * rx + ry * ry + rz * rz
        inv = inv_sqrt(d2)
        w = q[3] * (inv * inv * inv)
        return wp.vec3(a[0] + w * rx, a[1] + w * ry, a[2] + w * rz)

    @wp.func
    def integrate(p: wp.vec4, v: wp.vec4, a: wp.vec3):
        """(x', v'): v' = v + a dt, x' = x + v' dt, the masses and w copied."""
        vx = v[0] + a[0] * step
        vy = v[1] + a[1] * step
        vz = v[2] + a[2] * step
        return wp.vec4(p[0] + vx * step, p[1] + vy * step, p[2] + vz * step, p[3]), wp.vec4(vx, vy, vz, v[3])

    return interact, integrate


@functools.cache
def naive_kernel(softening2: float, dt: float, rsqrt: str):
    interact, integrate = kernels(softening2, dt, rsqrt)

    @wp.kernel(module="unique", enable_backward=False)
    def nbody_naive(pos: wp.array[wp.vec4], vel: wp.array[wp.vec4], pos_out: wp.array[wp.vec4],
                    vel_out: wp.array[wp.vec4], n: int):
        i = wp.tid()
        if i < n:
            p = pos[i]
            a = wp.vec3(0.0)
            for j in range(n):
                a = interact(p, pos[j], a)
            x1, v1 = integrate(p, vel[i], a)
            pos_out[i] = x1
            vel_out[i] = v1

    return nbody_naive


@functools.cache
def tiled_kernel(softening2: float, dt: float, rsqrt: str, tile: int, block_dim: int, bodies: int, unroll: int):
    """launch_tiled over ceil(n / (block_dim x bodies)) blocks; thread `lane` of block b owns bodies
    b * block_dim * bodies + lane + k * block_dim, k < bodies."""
    interact, integrate = kernels(softening2, dt, rsqrt)
    trips = tile // max(unroll, 1)
    per_trip = max(unroll, 1)
    Bodies = wp.types.matrix(shape=(bodies, 4), dtype=wp.float32)
    Accel = wp.types.matrix(shape=(bodies, 3), dtype=wp.float32)
    options = {"max_unroll": max(16, per_trip, bodies)}

    @wp.kernel(module="unique", enable_backward=False, module_options=options)
    def nbody_tiled(pos: wp.array[wp.vec4], vel: wp.array[wp.vec4], pos_out: wp.array[wp.vec4],
                    vel_out: wp.array[wp.vec4], n: int):
        b, lane = wp.tid()
        base = b * (block_dim * bodies) + lane
        mine = Bodies()
        for k in range(bodies):
            mine[k] = pos[wp.min(base + k * block_dim, n - 1)]  # past n: a copy, never stored
        acc = Accel()
        for start in range(0, n, tile):
            staged = wp.tile_load(pos, shape=tile, offset=start, storage="shared")
            for t in range(trips):
                for u in range(per_trip):
                    q = staged[t * per_trip + u]
                    for k in range(bodies):
                        acc[k] = interact(mine[k], q, acc[k])
        for k in range(bodies):
            i = base + k * block_dim
            if i < n:
                x1, v1 = integrate(mine[k], vel[i], acc[k])
                pos_out[i] = x1
                vel_out[i] = v1

    return nbody_tiled
