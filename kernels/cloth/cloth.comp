#version 430
// Mass-spring cloth (Warp's benchmark_cloth): one substep's shaders, the GLSL twin of cloth.cl.
// Injected after #version (gpgpu/workloads/cloth/geometry.py): DIM, N, M, LOCAL_SIZE (the 1-D
// shaders' local size), GROUP_X, GROUP_Y (the stencils'), HALO, COLLIDE, SOA (0: a vec4 per
// particle; 1: four rows of N floats), FUSED, CLEAR_FORCES, FLOAT_ATOMICS (1:
// GL_NV_shader_atomic_float, 2: GL_EXT_shader_atomic_float; scatter only), the float32 constants as
// bit patterns (KE_BITS ... SPHERE_R_BITS, see cloth.cl), the binding points B_X_IN, B_V_IN,
// B_X_OUT, B_V_OUT, B_F, B_TOPO0, B_TOPO1, and one entry: KERNEL_SCATTER, KERNEL_INTEGRATE,
// KERNEL_GATHER_CSR, KERNEL_STENCIL or KERNEL_STENCIL_LOCAL; or for xpbd KERNEL_XPBD with one of
// KERNEL_XPBD_PREDICT, KERNEL_XPBD_COLOUR (with COLOUR_BEGIN, COLOUR_COUNT: its springs) or
// KERNEL_XPBD_VELOCITY, the bindings B_X_IN, B_V_IN, B_P, B_V_OUT, B_TOPO0, B_TOPO1 and
// ALPHA_TILDE_BITS, INV_DT_BITS.
// 1-D shaders take their flat index from a 2-D dispatch (the host folds the groups into
// GL_MAX_COMPUTE_WORK_GROUP_COUNT) and guard it against N or M; nothing else is a uniform.

#if defined(KERNEL_SCATTER) && FLOAT_ATOMICS == 1
#extension GL_NV_shader_atomic_float : require
#elif defined(KERNEL_SCATTER) && FLOAT_ATOMICS == 2
#extension GL_EXT_shader_atomic_float : require
#endif

#if defined(KERNEL_STENCIL) || defined(KERNEL_STENCIL_LOCAL)
layout(local_size_x = GROUP_X, local_size_y = GROUP_Y) in;
#else
layout(local_size_x = LOCAL_SIZE) in;
#endif

#define CONST(bits) uintBitsToFloat(bits)
#define KE CONST(KE_BITS)
#define KD CONST(KD_BITS)
#define DT CONST(DT_BITS)
#define GRAVITY CONST(GRAVITY_BITS)
#define REST_STRUCT CONST(REST_STRUCT_BITS)
#define REST_SHEAR CONST(REST_SHEAR_BITS)
#define REST_BEND CONST(REST_BEND_BITS)
#define SPHERE_R CONST(SPHERE_R_BITS)

// ---- state buffers in the two layouts ---------------------------------------------------------
#if SOA
#define STATE float
#define LOAD(buf, i) vec4(buf[(i)], buf[N + (i)], buf[2 * N + (i)], buf[3 * N + (i)])
#define STORE(buf, i, a) { vec4 a_ = (a); buf[(i)] = a_.x; buf[N + (i)] = a_.y; buf[2 * N + (i)] = a_.z; \
                          buf[3 * N + (i)] = a_.w; }
#define COMPONENT(i, c) ((c) * N + (i))
#else
#define STATE vec4
#define LOAD(buf, i) buf[(i)]
#define STORE(buf, i, a) buf[(i)] = (a)
#define COMPONENT(i, c) (4 * (i) + (c))
#endif

#if !defined(KERNEL_XPBD_COLOUR)
layout(std430, binding = B_X_IN) readonly buffer XIn { STATE x_in[]; };
layout(std430, binding = B_V_IN) readonly buffer VIn { STATE v_in[]; };
#endif
#if defined(KERNEL_XPBD)
// xpbd: the destination positions p, written by the predict, updated in place by the colours and
// the sphere, and the destination velocities
layout(std430, binding = B_P) buffer P { STATE p[]; };
#if defined(KERNEL_XPBD_VELOCITY)
layout(std430, binding = B_V_OUT) writeonly buffer VOut { STATE v_out[]; };
#endif
#elif !defined(KERNEL_SCATTER) && (FUSED || defined(KERNEL_INTEGRATE))
layout(std430, binding = B_X_OUT) writeonly buffer XOut { STATE x_out[]; };
layout(std430, binding = B_V_OUT) writeonly buffer VOut { STATE v_out[]; };
#endif
#if defined(KERNEL_XPBD)
#elif defined(KERNEL_SCATTER)
layout(std430, binding = B_F) buffer F { float f[]; };  // added to atomically, component by component
#elif defined(KERNEL_INTEGRATE) || !FUSED
layout(std430, binding = B_F) buffer F { STATE f[]; };
#endif

uint flat_index() {
    return (gl_WorkGroupID.y * gl_NumWorkGroups.x + gl_WorkGroupID.x) * gl_WorkGroupSize.x + gl_LocalInvocationID.x;
}

// f_s of the spring (i, j) as seen from i (i's force gets -f_s); swapping i and j negates it bit for bit.
vec3 spring_force(vec4 xi, vec4 vi, vec4 xj, vec4 vj, float rest) {
    vec3 d = xi.xyz - xj.xyz;
    vec3 u = vi.xyz - vj.xyz;
    float l = sqrt(d.x * d.x + d.y * d.y + d.z * d.z);
    d *= 1.0 / l;
    float s = KE * (l - rest) + KD * (d.x * u.x + d.y * u.y + d.z * u.z);
    return d * s;
}

// Semi-implicit Euler for a moving particle (w > 0), then the sphere; a pinned one keeps its state.
void advance(inout vec4 x, inout vec4 v, vec3 force) {
    float w = x.w;
    if (w > 0.0) {
        vec3 vel = v.xyz + (force * w + vec3(0.0, GRAVITY, 0.0)) * DT;
        vec3 pos = x.xyz + vel * DT;
#if COLLIDE
        vec3 centre = vec3(CONST(SPHERE_X_BITS), CONST(SPHERE_Y_BITS), CONST(SPHERE_Z_BITS));
        vec3 q = pos - centre;
        float dist = sqrt(q.x * q.x + q.y * q.y + q.z * q.z);
        if (dist < SPHERE_R && dist > 0.0) {
            vec3 n = q * (1.0 / dist);
            pos = centre + n * SPHERE_R;
            float vn = min(vel.x * n.x + vel.y * n.y + vel.z * n.z, 0.0);  // the inward part only
            vel -= n * vn;
        }
#endif
        x = vec4(pos, w);
        v = vec4(vel, v.w);
    }
}

#if FUSED
#define FINISH(i, xi, vi, force) { advance(xi, vi, force); STORE(x_out, i, xi); STORE(v_out, i, vi); }
#else
#define FINISH(i, xi, vi, force) STORE(f, i, vec4(force, 0.0))
#endif

// ---- per spring, float atomics ----------------------------------------------------------------
#if defined(KERNEL_SCATTER)
layout(std430, binding = B_TOPO0) readonly buffer Springs { uvec2 springs[]; };
layout(std430, binding = B_TOPO1) readonly buffer Rest { float rest[]; };
void main() {
    uint s = flat_index();
    if (s >= uint(M)) return;
    uint i = springs[s].x, j = springs[s].y;
    vec3 fs = spring_force(LOAD(x_in, i), LOAD(v_in, i), LOAD(x_in, j), LOAD(v_in, j), rest[s]);
    atomicAdd(f[COMPONENT(i, 0)], -fs.x);
    atomicAdd(f[COMPONENT(i, 1)], -fs.y);
    atomicAdd(f[COMPONENT(i, 2)], -fs.z);
    atomicAdd(f[COMPONENT(j, 0)], fs.x);
    atomicAdd(f[COMPONENT(j, 1)], fs.y);
    atomicAdd(f[COMPONENT(j, 2)], fs.z);
}
#endif

// ---- integrate: the second pass of the split forms ------------------------------------------
#if defined(KERNEL_INTEGRATE)
void main() {
    uint i = flat_index();
    if (i >= uint(N)) return;
    vec4 xi = LOAD(x_in, i), vi = LOAD(v_in, i);
    advance(xi, vi, LOAD(f, i).xyz);
#if CLEAR_FORCES
    STORE(f, i, vec4(0.0));
#endif
    STORE(x_out, i, xi);
    STORE(v_out, i, vi);
}
#endif

// ---- gather over the CSR adjacency: edges (neighbour, rest length's bits) -------------------
#if defined(KERNEL_GATHER_CSR)
layout(std430, binding = B_TOPO0) readonly buffer Rows { uint rows[]; };
layout(std430, binding = B_TOPO1) readonly buffer Edges { uvec2 edges[]; };
void main() {
    uint i = flat_index();
    if (i >= uint(N)) return;
    vec4 xi = LOAD(x_in, i), vi = LOAD(v_in, i);
    vec3 force = vec3(0.0);
    uint end = rows[i + 1u];
    for (uint k = rows[i]; k < end; ++k) {
        uvec2 e = edges[k];
        force -= spring_force(xi, vi, LOAD(x_in, e.x), LOAD(v_in, e.x), uintBitsToFloat(e.y));
    }
    FINISH(i, xi, vi, force);
}
#endif

// ---- the stencils: 12 neighbours in ascending index (model.OFFSETS) -------------------------
#define FOR_NEIGHBOURS(X) \
    X(0, -2, REST_BEND) X(-1, -1, REST_SHEAR) X(0, -1, REST_STRUCT) X(1, -1, REST_SHEAR) \
    X(-2, 0, REST_BEND) X(-1, 0, REST_STRUCT) X(1, 0, REST_STRUCT) X(2, 0, REST_BEND) \
    X(-1, 1, REST_SHEAR) X(0, 1, REST_STRUCT) X(1, 1, REST_SHEAR) X(0, 2, REST_BEND)
#define INSIDE(dx, dy) (ix + (dx) >= 0 && ix + (dx) < DIM && iy + (dy) >= 0 && iy + (dy) < DIM)

#if defined(KERNEL_STENCIL)
#define FROM_GLOBAL(dx, dy, rest) \
    if (INSIDE(dx, dy)) { \
        int j = i + (dy) * DIM + (dx); \
        force -= spring_force(xi, vi, LOAD(x_in, j), LOAD(v_in, j), rest); \
    }
void main() {
    int ix = int(gl_GlobalInvocationID.x), iy = int(gl_GlobalInvocationID.y);
    if (ix >= DIM || iy >= DIM) return;
    int i = iy * DIM + ix;
    vec4 xi = LOAD(x_in, i), vi = LOAD(v_in, i);
    vec3 force = vec3(0.0);
    FOR_NEIGHBOURS(FROM_GLOBAL)
    FINISH(i, xi, vi, force);
}
#endif

#if defined(KERNEL_STENCIL_LOCAL)
// The group's particles and a 2-wide halo, x, y, z of positions and velocities (a neighbour's w is
// never read): vec4 tiles in the vec4 layout, six component tiles in the rows layout.
#define TILE_W (GROUP_X + 2 * HALO)
#define TILE_H (GROUP_Y + 2 * HALO)
#if SOA
shared float tile[6][TILE_H][TILE_W];
#define TILE_PUT(row, col, a, b) { tile[0][row][col] = a.x; tile[1][row][col] = a.y; tile[2][row][col] = a.z; \
                                   tile[3][row][col] = b.x; tile[4][row][col] = b.y; tile[5][row][col] = b.z; }
#define TILE_X(row, col) vec4(tile[0][row][col], tile[1][row][col], tile[2][row][col], 0.0)
#define TILE_V(row, col) vec4(tile[3][row][col], tile[4][row][col], tile[5][row][col], 0.0)
#else
shared vec4 tile_x[TILE_H][TILE_W];
shared vec4 tile_v[TILE_H][TILE_W];
#define TILE_PUT(row, col, a, b) { tile_x[row][col] = a; tile_v[row][col] = b; }
#define TILE_X(row, col) tile_x[row][col]
#define TILE_V(row, col) tile_v[row][col]
#endif
#define FROM_TILE(dx, dy, rest) \
    if (INSIDE(dx, dy)) force -= spring_force(xi, vi, TILE_X(ty + (dy), tx + (dx)), TILE_V(ty + (dy), tx + (dx)), rest);
void main() {
    int lx = int(gl_LocalInvocationID.x), ly = int(gl_LocalInvocationID.y);
    int x0 = int(gl_WorkGroupID.x) * GROUP_X - HALO, y0 = int(gl_WorkGroupID.y) * GROUP_Y - HALO;
    for (int t = ly * GROUP_X + lx; t < TILE_W * TILE_H; t += GROUP_X * GROUP_Y) {
        int row = t / TILE_W, col = t - row * TILE_W;
        int gx = x0 + col, gy = y0 + row;
        if (gx >= 0 && gx < DIM && gy >= 0 && gy < DIM) {  // outside the grid: never read
            TILE_PUT(row, col, LOAD(x_in, gy * DIM + gx), LOAD(v_in, gy * DIM + gx));
        }
    }
    barrier();
    int ix = x0 + HALO + lx, iy = y0 + HALO + ly;
    if (ix >= DIM || iy >= DIM) return;
    int tx = lx + HALO, ty = ly + HALO, i = iy * DIM + ix;
    vec4 xi = LOAD(x_in, i), vi = LOAD(v_in, i);  // its own state (w included) from global memory
    vec3 force = vec3(0.0);
    FOR_NEIGHBOURS(FROM_TILE)
    FINISH(i, xi, vi, force);
}
#endif

// ---- XPBD (cloth.cl's xpbd_* kernels, the same operation order) -------------------------------
#if defined(KERNEL_XPBD)
#define ALPHA_TILDE CONST(ALPHA_TILDE_BITS)
#define INV_DT CONST(INV_DT_BITS)
#endif

#if defined(KERNEL_XPBD_PREDICT)
void main() {
    uint i = flat_index();
    if (i >= uint(N)) return;
    vec4 xi = LOAD(x_in, i), vi = LOAD(v_in, i);
    if (xi.w > 0.0) {
        float vy = vi.y + GRAVITY * DT;
        xi = vec4(xi.x + vi.x * DT, xi.y + vy * DT, xi.z + vi.z * DT, xi.w);
    }
    STORE(p, i, xi);
}
#endif

#if defined(KERNEL_XPBD_COLOUR)
layout(std430, binding = B_TOPO0) readonly buffer Springs { uvec2 springs[]; };
layout(std430, binding = B_TOPO1) readonly buffer Rest { float rest[]; };
void main() {
    uint s = flat_index();
    if (s >= uint(COLOUR_COUNT)) return;
    s += uint(COLOUR_BEGIN);
    uint i = springs[s].x, j = springs[s].y;
    vec4 pi = LOAD(p, i), pj = LOAD(p, j);
    float dx = pi.x - pj.x, dy = pi.y - pj.y, dz = pi.z - pj.z;
    float l = sqrt(dx * dx + dy * dy + dz * dz);
    if (!(l > 0.0)) return;  // coincident ends: no direction (never on this cloth)
    float dl = -(l - rest[s]) / ((pi.w + pj.w) + ALPHA_TILDE);
    float k = dl / l;
    if (pi.w > 0.0) {
        float a = pi.w * k;
        STORE(p, i, vec4(pi.x + a * dx, pi.y + a * dy, pi.z + a * dz, pi.w));
    }
    if (pj.w > 0.0) {
        float b = pj.w * k;
        STORE(p, j, vec4(pj.x - b * dx, pj.y - b * dy, pj.z - b * dz, pj.w));
    }
}
#endif

#if defined(KERNEL_XPBD_VELOCITY)
void main() {
    uint i = flat_index();
    if (i >= uint(N)) return;
    vec4 xi = LOAD(x_in, i), vi = LOAD(v_in, i), pi = LOAD(p, i);
    if (xi.w > 0.0) {
#if COLLIDE
        vec3 centre = vec3(CONST(SPHERE_X_BITS), CONST(SPHERE_Y_BITS), CONST(SPHERE_Z_BITS));
        vec3 q = pi.xyz - centre;
        float dist = sqrt(q.x * q.x + q.y * q.y + q.z * q.z);
        if (dist < SPHERE_R && dist > 0.0) {
            float inv = 1.0 / dist;
            pi = vec4(centre.x + (q.x * inv) * SPHERE_R, centre.y + (q.y * inv) * SPHERE_R,
                      centre.z + (q.z * inv) * SPHERE_R, pi.w);
            STORE(p, i, pi);
        }
#endif
        vi = vec4((pi.x - xi.x) * INV_DT, (pi.y - xi.y) * INV_DT, (pi.z - xi.z) * INV_DT, vi.w);
    }
    STORE(v_out, i, vi);
}
#endif
