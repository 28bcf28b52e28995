// Mass-spring cloth (Warp's benchmark_cloth): one substep's kernels. Model: gpgpu/workloads/cloth/model.py.
// Injected (gpgpu/workloads/cloth/geometry.py): DIM, N (particles), M (springs), GROUP_X, GROUP_Y
// (2-D stencils), HALO (2), COLLIDE (0 / 1), SOA (0: float4 per particle, x y z w; 1: four rows of N
// floats, x row, y row, z row, w row), SQRT_BUILTIN (1: __builtin_sqrtf, an LLVM intrinsic PoCL can
// vectorise across work-items; 0: the OpenCL sqrt), ATOMIC_MODE (0 compare-and-swap on the float's
// bits, 1 cl_ext_float_atomics, 2 NVIDIA inline-PTX red.global.add.f32), CLEAR_FORCES (integrate
// clears f after reading it: the scatter's accumulator), FUSED (gathers: integrate in the same
// launch and write the next state; else write the force), and the float32 constants as bit
// patterns: KE_BITS, KD_BITS, DT_BITS, GRAVITY_BITS, REST_STRUCT_BITS, REST_SHEAR_BITS,
// REST_BEND_BITS, SPHERE_X_BITS, SPHERE_Y_BITS, SPHERE_Z_BITS, SPHERE_R_BITS.
// State: positions (x, y, z, inverse mass) and velocities (x, y, z, 0) in the layout SOA picks; forces
// (x, y, z, 0) likewise.
// Kernels:
//   springs_scatter   per spring: f_s into both ends' forces with float atomics
//   integrate         per particle: the Euler step from (x, v, f) into the next state
//   gather_csr        per particle: its springs from the CSR adjacency, then (FUSED) the step
//   stencil           per particle on the grid: 12 implicit neighbours, then (FUSED) the step
//   stencil_local     stencil reading a work-group tile with a 2-wide halo from local memory
//
// The arithmetic is scalar: PoCL vectorises a kernel across its work-items only where no value is a
// vector (a float4 load, or x, y, z loads LLVM's SLP pass fuses into a <2 x float>, stops it), and
// a GPU issues scalar instructions per thread anyway. In the float4 layout each particle is still
// read with one 16-byte load. Vec is passed by pointer, never by value: the x86-64 ABI hands a
// struct of four floats over as two <2 x float>, which is a vector again.

#define CONST(bits) as_float((uint)(bits))
#define KE CONST(KE_BITS)
#define KD CONST(KD_BITS)
#define DT CONST(DT_BITS)
#define GRAVITY CONST(GRAVITY_BITS)
#define REST_STRUCT CONST(REST_STRUCT_BITS)
#define REST_SHEAR CONST(REST_SHEAR_BITS)
#define REST_BEND CONST(REST_BEND_BITS)
#define SPHERE_R CONST(SPHERE_R_BITS)

#if SQRT_BUILTIN
#define SQRT(v) __builtin_sqrtf(v)
#else
#define SQRT(v) sqrt(v)
#endif

#if ATOMIC_MODE == 1
#pragma OPENCL EXTENSION cl_ext_float_atomics : enable
#endif

typedef struct { float x, y, z, w; } Vec;

// ---- the two layouts --------------------------------------------------------------------------
#if SOA
inline void load(Vec* r, const __global float* p, int i) {
    r->x = p[i];
    r->y = p[N + i];
    r->z = p[2 * N + i];
    r->w = p[3 * N + i];
}
inline void store(__global float* p, int i, const Vec* a) {
    p[i] = a->x;
    p[N + i] = a->y;
    p[2 * N + i] = a->z;
    p[3 * N + i] = a->w;
}
#define COMPONENT(i, c) ((c) * N + (i))
#else
inline void load(Vec* r, const __global float* p, int i) {
    float4 t = ((const __global float4*)p)[i];  // one 16-byte load
    r->x = t.x;
    r->y = t.y;
    r->z = t.z;
    r->w = t.w;
}
inline void store(__global float* p, int i, const Vec* a) {
    ((__global float4*)p)[i] = (float4)(a->x, a->y, a->z, a->w);
}
#define COMPONENT(i, c) (4 * (i) + (c))
#endif

// f_s of the spring (i, j) as seen from i: i's force gets -f_s. Swapping i and j negates x_ij,
// v_ij and d exactly, so j's -f_s(j, i) is bit for bit +f_s(i, j): the gathers' sums stay
// antisymmetric (no fast-math anywhere: the operation order is the source's).
inline void spring_force(Vec* f, const Vec* xi, const Vec* vi, const Vec* xj, const Vec* vj, float rest) {
    float dx = xi->x - xj->x, dy = xi->y - xj->y, dz = xi->z - xj->z;
    float ux = vi->x - vj->x, uy = vi->y - vj->y, uz = vi->z - vj->z;
    float l = SQRT(dx * dx + dy * dy + dz * dz);
    float inv = 1.0f / l;
    dx *= inv;
    dy *= inv;
    dz *= inv;
    float s = KE * (l - rest) + KD * (dx * ux + dy * uy + dz * uz);
    f->x = dx * s;
    f->y = dy * s;
    f->z = dz * s;
}

// Semi-implicit Euler for a moving particle (w > 0), then the sphere; a pinned one keeps its
// state bit for bit.
inline void advance(Vec* x, Vec* v, const Vec* f) {
    float w = x->w;
    if (w > 0.0f) {
        float vx = v->x + (f->x * w) * DT, vy = v->y + (f->y * w + GRAVITY) * DT, vz = v->z + (f->z * w) * DT;
        float px = x->x + vx * DT, py = x->y + vy * DT, pz = x->z + vz * DT;
#if COLLIDE
        float cx = CONST(SPHERE_X_BITS), cy = CONST(SPHERE_Y_BITS), cz = CONST(SPHERE_Z_BITS);
        float qx = px - cx, qy = py - cy, qz = pz - cz;
        float dist = SQRT(qx * qx + qy * qy + qz * qz);
        if (dist < SPHERE_R && dist > 0.0f) {
            float inv = 1.0f / dist;
            float nx = qx * inv, ny = qy * inv, nz = qz * inv;
            px = cx + nx * SPHERE_R;
            py = cy + ny * SPHERE_R;
            pz = cz + nz * SPHERE_R;
            float vn = vx * nx + vy * ny + vz * nz;
            vn = vn < 0.0f ? vn : 0.0f;  // the inward part only (fmin is a library call PoCL cannot widen)
            vx -= nx * vn;
            vy -= ny * vn;
            vz -= nz * vn;
        }
#endif
        x->x = px;
        x->y = py;
        x->z = pz;
        v->x = vx;
        v->y = vy;
        v->z = vz;
    }
}

// ---- scatter --------------------------------------------------------------------------------
#if ATOMIC_MODE == 0
// OpenCL 1.2 has no float atomics: a compare-and-swap loop over the float's bits.
inline void atomic_add_f(volatile __global float* target, float value) {
    union { unsigned int u; float f; } seen, wanted;
    seen.f = *target;
    while (1) {
        wanted.f = seen.f + value;
        unsigned int old = atomic_cmpxchg((volatile __global unsigned int*)target, seen.u, wanted.u);
        if (old == seen.u) return;
        seen.u = old;
    }
}
#elif ATOMIC_MODE == 1
inline void atomic_add_f(volatile __global float* target, float value) {
    atomic_fetch_add_explicit((volatile __global atomic_float*)target, value, memory_order_relaxed,
                              memory_scope_device);
}
#else
// NVIDIA's OpenCL offers no float-atomic extension: the hardware's reduction through PTX (a
// global pointer's generic address is its global address there).
inline void atomic_add_f(volatile __global float* target, float value) {
    asm volatile("red.global.add.f32 [%0], %1;" : : "l"((size_t)target), "f"(value) : "memory");
}
#endif

__kernel void springs_scatter(const __global float* restrict x, const __global float* restrict v,
                              const __global uint2* restrict springs, const __global float* restrict rest,
                              volatile __global float* f) {
    int s = get_global_id(0);
    if (s >= M) return;
    uint2 ij = springs[s];
    int i = ij.x, j = ij.y;
    Vec xi, vi, xj, vj, fs;
    load(&xi, x, i);
    load(&vi, v, i);
    load(&xj, x, j);
    load(&vj, v, j);
    spring_force(&fs, &xi, &vi, &xj, &vj, rest[s]);
    atomic_add_f(f + COMPONENT(i, 0), -fs.x);
    atomic_add_f(f + COMPONENT(i, 1), -fs.y);
    atomic_add_f(f + COMPONENT(i, 2), -fs.z);
    atomic_add_f(f + COMPONENT(j, 0), fs.x);
    atomic_add_f(f + COMPONENT(j, 1), fs.y);
    atomic_add_f(f + COMPONENT(j, 2), fs.z);
}

// ---- integrate (the second pass of the split forms) ------------------------------------------
__kernel void integrate(const __global float* restrict x, const __global float* restrict v,
                        __global float* restrict f, __global float* restrict x_out, __global float* restrict v_out) {
    int i = get_global_id(0);
    if (i >= N) return;
    Vec xi, vi, fi;
    load(&xi, x, i);
    load(&vi, v, i);
    load(&fi, f, i);
    advance(&xi, &vi, &fi);
#if CLEAR_FORCES
    Vec zero = {0.0f, 0.0f, 0.0f, 0.0f};
    store(f, i, &zero);
#endif
    store(x_out, i, &xi);
    store(v_out, i, &vi);
}

// The end of a gather: the step into the next state (fused), or the force for integrate.
#if FUSED
#define GATHER_OUT __global float* restrict x_out, __global float* restrict v_out
#define FINISH(i, xi, vi, force) do { advance(&(xi), &(vi), &(force)); store(x_out, (i), &(xi)); \
                                      store(v_out, (i), &(vi)); } while (0)
#else
#define GATHER_OUT __global float* restrict f_out
#define FINISH(i, xi, vi, force) store(f_out, (i), &(force))
#endif
#define SUBTRACT(force, fs) do { force.x -= fs.x; force.y -= fs.y; force.z -= fs.z; } while (0)

// ---- gather over the CSR adjacency ----------------------------------------------------------
// edges[k] = (neighbour index, rest length's bits), rows[i] .. rows[i + 1] the edges of i.
__kernel void gather_csr(const __global float* restrict x, const __global float* restrict v,
                         const __global uint* restrict rows, const __global uint2* restrict edges, GATHER_OUT) {
    int i = get_global_id(0);
    if (i >= N) return;
    Vec xi, vi, xj, vj, fs;
    load(&xi, x, i);
    load(&vi, v, i);
    Vec force = {0.0f, 0.0f, 0.0f, 0.0f};
    uint end = rows[i + 1];
    for (uint k = rows[i]; k < end; ++k) {
        uint2 e = edges[k];
        load(&xj, x, e.x);
        load(&vj, v, e.x);
        spring_force(&fs, &xi, &vi, &xj, &vj, as_float(e.y));
        SUBTRACT(force, fs);
    }
    FINISH(i, xi, vi, force);
}

// ---- the structured-grid stencil ------------------------------------------------------------
// The 12 neighbours in ascending index (model.OFFSETS): the order gather_csr sums them in.
#define FOR_NEIGHBOURS(X) \
    X(0, -2, REST_BEND) X(-1, -1, REST_SHEAR) X(0, -1, REST_STRUCT) X(1, -1, REST_SHEAR) \
    X(-2, 0, REST_BEND) X(-1, 0, REST_STRUCT) X(1, 0, REST_STRUCT) X(2, 0, REST_BEND) \
    X(-1, 1, REST_SHEAR) X(0, 1, REST_STRUCT) X(1, 1, REST_SHEAR) X(0, 2, REST_BEND)

#define INSIDE(dx, dy) (ix + (dx) >= 0 && ix + (dx) < DIM && iy + (dy) >= 0 && iy + (dy) < DIM)

#define FROM_GLOBAL(dx, dy, rest) \
    if (INSIDE(dx, dy)) { \
        int j = i + (dy) * DIM + (dx); \
        load(&xj, x, j); \
        load(&vj, v, j); \
        spring_force(&fs, &xi, &vi, &xj, &vj, rest); \
        SUBTRACT(force, fs); \
    }

__kernel __attribute__((reqd_work_group_size(GROUP_X, GROUP_Y, 1)))
void stencil(const __global float* restrict x, const __global float* restrict v, GATHER_OUT) {
    int ix = get_global_id(0), iy = get_global_id(1);
    if (ix >= DIM || iy >= DIM) return;
    int i = iy * DIM + ix;
    Vec xi, vi, xj, vj, fs;
    load(&xi, x, i);
    load(&vi, v, i);
    Vec force = {0.0f, 0.0f, 0.0f, 0.0f};
    FOR_NEIGHBOURS(FROM_GLOBAL)
    FINISH(i, xi, vi, force);
}

// ---- the stencil through a local tile -------------------------------------------------------
// The group's particles and a 2-wide halo, positions and velocities (x, y, z: a neighbour's w is
// never read): float4 tiles in the float4 layout (one 16-byte local load), six component tiles in
// the rows layout (scalar loads, which PoCL vectorises).
#define TILE_W (GROUP_X + 2 * HALO)
#define TILE_H (GROUP_Y + 2 * HALO)
#if SOA
#define TILE_DECLARE __local float tile[6][TILE_H][TILE_W]
#define TILE_PUT(row, col, a, b) { tile[0][row][col] = a.x; tile[1][row][col] = a.y; tile[2][row][col] = a.z; \
                                   tile[3][row][col] = b.x; tile[4][row][col] = b.y; tile[5][row][col] = b.z; }
#define TILE_GET(row, col, a, b) { a.x = tile[0][row][col]; a.y = tile[1][row][col]; a.z = tile[2][row][col]; \
                                   b.x = tile[3][row][col]; b.y = tile[4][row][col]; b.z = tile[5][row][col]; }
#else
#define TILE_DECLARE __local float4 tile_x[TILE_H][TILE_W]; __local float4 tile_v[TILE_H][TILE_W]
#define TILE_PUT(row, col, a, b) { tile_x[row][col] = (float4)(a.x, a.y, a.z, a.w); \
                                   tile_v[row][col] = (float4)(b.x, b.y, b.z, b.w); }
#define TILE_GET(row, col, a, b) { float4 p_ = tile_x[row][col], q_ = tile_v[row][col]; \
                                   a.x = p_.x; a.y = p_.y; a.z = p_.z; b.x = q_.x; b.y = q_.y; b.z = q_.z; }
#endif
#define FROM_TILE(dx, dy, rest) \
    if (INSIDE(dx, dy)) { \
        TILE_GET(ty + (dy), tx + (dx), xj, vj); \
        spring_force(&fs, &xi, &vi, &xj, &vj, rest); \
        SUBTRACT(force, fs); \
    }

__kernel __attribute__((reqd_work_group_size(GROUP_X, GROUP_Y, 1)))
void stencil_local(const __global float* restrict x, const __global float* restrict v, GATHER_OUT) {
    TILE_DECLARE;
    int lx = get_local_id(0), ly = get_local_id(1);
    int x0 = get_group_id(0) * GROUP_X - HALO, y0 = get_group_id(1) * GROUP_Y - HALO;
    for (int t = ly * GROUP_X + lx; t < TILE_W * TILE_H; t += GROUP_X * GROUP_Y) {
        int row = t / TILE_W, col = t - row * TILE_W;
        int gx = x0 + col, gy = y0 + row;
        if (gx >= 0 && gx < DIM && gy >= 0 && gy < DIM) {  // outside the grid: never read
            Vec a, b;
            load(&a, x, gy * DIM + gx);
            load(&b, v, gy * DIM + gx);
            TILE_PUT(row, col, a, b);
        }
    }
    barrier(CLK_LOCAL_MEM_FENCE);
    int ix = x0 + HALO + lx, iy = y0 + HALO + ly;
    if (ix >= DIM || iy >= DIM) return;
    int tx = lx + HALO, ty = ly + HALO, i = iy * DIM + ix;
    Vec xi, vi, xj, vj, fs;
    load(&xi, x, i);  // its own state (w included) from global memory: the tile keeps x, y, z only
    load(&vi, v, i);
    xj.w = vj.w = 0.0f;
    Vec force = {0.0f, 0.0f, 0.0f, 0.0f};
    FOR_NEIGHBOURS(FROM_TILE)
    FINISH(i, xi, vi, force);
}

// ---- XPBD (the xpbd variant; model.py's xpbd_substep64) --------------------------------------
// Per substep: xpbd_predict (p = x + (v + g dt) dt for a moving particle, into the destination
// positions), xpbd_colour once per colour (springs[begin .. begin + count): no particle twice in
// one colour, so p is updated in place without races), xpbd_velocity (the sphere projects p, then
// v = (p - x) INV_DT). One Gauss-Seidel iteration: lambda is 0 when a constraint is projected, so
// dlambda = -C / (w_i + w_j + ALPHA_TILDE). Injected: ALPHA_TILDE_BITS, INV_DT_BITS.
#define ALPHA_TILDE CONST(ALPHA_TILDE_BITS)
#define INV_DT CONST(INV_DT_BITS)

__kernel void xpbd_predict(const __global float* restrict x, const __global float* restrict v,
                           __global float* restrict p) {
    int i = get_global_id(0);
    if (i >= N) return;
    Vec xi, vi;
    load(&xi, x, i);
    load(&vi, v, i);
    if (xi.w > 0.0f) {
        float vy = vi.y + GRAVITY * DT;
        xi.x = xi.x + vi.x * DT;
        xi.y = xi.y + vy * DT;
        xi.z = xi.z + vi.z * DT;
    }
    store(p, i, &xi);
}

__kernel void xpbd_colour(__global float* restrict p, const __global uint2* restrict springs,
                          const __global float* restrict rest, int begin, int count) {
    int s = get_global_id(0);
    if (s >= count) return;
    s += begin;
    uint2 ij = springs[s];
    int i = ij.x, j = ij.y;
    Vec pi, pj;
    load(&pi, p, i);
    load(&pj, p, j);
    float dx = pi.x - pj.x, dy = pi.y - pj.y, dz = pi.z - pj.z;
    float l = SQRT(dx * dx + dy * dy + dz * dz);
    if (!(l > 0.0f)) return;  // coincident ends: no direction (never on this cloth)
    float dl = -(l - rest[s]) / ((pi.w + pj.w) + ALPHA_TILDE);
    float k = dl / l;
    if (pi.w > 0.0f) {
        float a = pi.w * k;
        pi.x = pi.x + a * dx;
        pi.y = pi.y + a * dy;
        pi.z = pi.z + a * dz;
        store(p, i, &pi);
    }
    if (pj.w > 0.0f) {
        float b = pj.w * k;
        pj.x = pj.x - b * dx;
        pj.y = pj.y - b * dy;
        pj.z = pj.z - b * dz;
        store(p, j, &pj);
    }
}

__kernel void xpbd_velocity(const __global float* restrict x, const __global float* restrict v,
                            __global float* restrict p, __global float* restrict v_out) {
    int i = get_global_id(0);
    if (i >= N) return;
    Vec xi, vi, pi;
    load(&xi, x, i);
    load(&vi, v, i);
    load(&pi, p, i);
    if (xi.w > 0.0f) {
#if COLLIDE
        float cx = CONST(SPHERE_X_BITS), cy = CONST(SPHERE_Y_BITS), cz = CONST(SPHERE_Z_BITS);
        float qx = pi.x - cx, qy = pi.y - cy, qz = pi.z - cz;
        float dist = SQRT(qx * qx + qy * qy + qz * qz);
        if (dist < SPHERE_R && dist > 0.0f) {
            float inv = 1.0f / dist;
            pi.x = cx + (qx * inv) * SPHERE_R;
            pi.y = cy + (qy * inv) * SPHERE_R;
            pi.z = cz + (qz * inv) * SPHERE_R;
            store(p, i, &pi);
        }
#endif
        vi.x = (pi.x - xi.x) * INV_DT;
        vi.y = (pi.y - xi.y) * INV_DT;
        vi.z = (pi.z - xi.z) * INV_DT;
    }
    store(v_out, i, &vi);
}
