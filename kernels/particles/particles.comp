#version 430
// Particles: one DEM step; the GLSL twin of particles.cl (the model is stated in
// gpgpu/workloads/particles/__init__.py).
// Injected after #version: SOA (0 vec4 position / velocity, 1 x, y, z planes of n floats),
// LOCAL_SIZE, SCAN_LOCAL and SCAN_ITEMS (the counting sort's scan), and one entry:
// KERNEL_BRUTE, KERNEL_BIN, KERNEL_CELLS, KERNEL_GRID_COUNT, KERNEL_SCAN_BLOCKS,
// KERNEL_ADD_OFFSETS, KERNEL_SCATTER, KERNEL_RANK, KERNEL_REORDER, KERNEL_SORTED (with REORDERED
// 0: neighbours through order[], 1: positions / velocities already in sorted order).
// The step's constants come from one uniform block (binding 0), the same fields as the OpenCL
// struct. Uniforms: group_count (work-groups: the host folds them into a 2-D dispatch) and n (the
// scan's values at this level). Storage bindings stay in 0..7 (GL's guaranteed minimum):
//   particle entries: 0 pos, 1 vel, 2 pos_out, 3 vel_out, 4 neighbour counts (debug),
//                     5 cell counters / cell_start, 6 cell lists / order, 7 overflow
//   grid build:       0 pos, 4 unsorted, 5 counters / cell_start, 6 cell of particle,
//                     7 slot of particle / order (rank)
//   scan:             0 input, 1 output, 2 block sums / offsets
// GLSL core has no float atomics: every gather writes its own particle; the only atomics are
// the integer cell counters.

#if defined(KERNEL_SCAN_BLOCKS)
layout(local_size_x = SCAN_LOCAL) in;
#elif defined(KERNEL_ADD_OFFSETS)
layout(local_size_x = SCAN_LOCAL) in;
#else
layout(local_size_x = LOCAL_SIZE) in;
#endif

layout(std140, binding = 0) uniform ParamsBlock {
    uint n;
    int grid;
    uint capacity;
    uint write_counts;
    uint walls;
    uint collider;
    uint pad0;
    uint pad1;
    float dt, radius, diam, diam2, inv_diam, half_g, limit, drag;
    float spring, damping, shear, restitution, col_r, pad2, pad3, pad4;
    float gx, gy, gz, wx, wy, wz, cx, cy, cz;
} prm;

uniform uint group_count;
uniform uint n;

uint flat_group() { return gl_WorkGroupID.y * gl_NumWorkGroups.x + gl_WorkGroupID.x; }
uint flat_id() { return flat_group() * gl_WorkGroupSize.x + gl_LocalInvocationID.x; }

#if SOA
#define STATE_T float
#define LOAD(b, i) vec3(b[i], b[prm.n + (i)], b[2u * prm.n + (i)])
#define STORE(b, i, v) { vec3 v_ = (v); b[i] = v_.x; b[prm.n + (i)] = v_.y; b[2u * prm.n + (i)] = v_.z; }
#else
#define STATE_T vec4
#define LOAD(b, i) (b[i].xyz)
#define STORE(b, i, v) { b[i] = vec4((v), 0.0); }
#endif

// ---- the model ------------------------------------------------------------------------------
int cell_coord(float p) {
    return clamp(int(floor((p + 1.0) * prm.half_g)), 0, prm.grid - 1);
}

ivec3 cell_of(vec3 x) { return ivec3(cell_coord(x.x), cell_coord(x.y), cell_coord(x.z)); }

uint cell_id(ivec3 c) { return (uint(c.z) * uint(prm.grid) + uint(c.y)) * uint(prm.grid) + uint(c.x); }

// The force on i from j once they touch: d = x_j - x_i with 0 < d2 = |d|^2 < (2r)^2, v_rel = v_j - v_i;
// callers test the distance first (`near`) and load v_j only for a contact (most candidates of a
// grid walk are not one). A pair at distance 0 (i itself) has no normal and no force.
bool near(float d2) { return d2 < prm.diam2 && d2 > 0.0; }

void touch(vec3 d, float d2, vec3 vrel, inout vec3 f, inout uint k) {
    float dist = sqrt(d2);
    vec3 nrm = d / dist;
    float delta = prm.diam - dist;
    vec3 vt = vrel - dot(vrel, nrm) * nrm;
    // damping and shear scale with the overlap fraction: continuous at first touch
    f += (delta * prm.inv_diam) * (prm.damping * vrel + prm.shear * vt) - (prm.spring * delta) * nrm;
    k += 1u;
}

// Neighbour j in global memory: the distance test on its position, its velocity only on contact.
#define VISIT(j, xi, vi, f, k) { \
        uint j_ = (j); \
        vec3 d_ = LOAD(pos, j_) - (xi); \
        float d2_ = dot(d_, d_); \
        if (near(d2_)) touch(d_, d2_, LOAD(vel, j_) - (vi), f, k); \
    }

// Semi-implicit Euler from the input state, then the walls, then the collider.
void integrate(vec3 xi, vec3 vi, vec3 f, out vec3 x, out vec3 v) {
    vec3 g = vec3(prm.gx, prm.gy, prm.gz), w = vec3(prm.wx, prm.wy, prm.wz);
    v = vi + prm.dt * (g + prm.drag * (w - vi) + f);
    x = xi + prm.dt * v;
    float e = prm.restitution;
    if (prm.walls != 0u) {
        float lim = prm.limit;
        for (int a = 0; a < 3; ++a) {
            if (x[a] > lim) { x[a] = lim; v[a] *= -e; } else if (x[a] < -lim) { x[a] = -lim; v[a] *= -e; }
        }
    }
    if (prm.collider != 0u) {
        vec3 c = vec3(prm.cx, prm.cy, prm.cz);
        vec3 dc = x - c;
        float dist = sqrt(dot(dc, dc));
        if (dist < prm.col_r && dist > 0.0) {
            vec3 nrm = dc / dist;
            x = c + nrm * prm.col_r;
            float vn = dot(v, nrm);
            if (vn < 0.0) v -= ((1.0 + e) * vn) * nrm;  // reflect only what moves inward
        }
    }
}

#if defined(KERNEL_BRUTE) || defined(KERNEL_CELLS) || defined(KERNEL_SORTED)
layout(std430, binding = 0) readonly buffer Pos { STATE_T pos[]; };
layout(std430, binding = 1) readonly buffer Vel { STATE_T vel[]; };
layout(std430, binding = 2) writeonly buffer PosOut { STATE_T pos_out[]; };
layout(std430, binding = 3) writeonly buffer VelOut { STATE_T vel_out[]; };
layout(std430, binding = 4) writeonly buffer Counts { uint counts[]; };

void finish(uint i, vec3 xi, vec3 vi, vec3 f, uint k) {
    vec3 x, v;
    integrate(xi, vi, f, x, v);
    STORE(pos_out, i, x);
    STORE(vel_out, i, v);
    if (prm.write_counts != 0u) counts[i] = k;
}
#endif

// ---- brute force ------------------------------------------------------------------------------
#if defined(KERNEL_BRUTE)
shared vec4 tile_x[LOCAL_SIZE];
shared vec4 tile_v[LOCAL_SIZE];

void main() {
    if (flat_group() >= group_count) return;
    uint count = prm.n, i = flat_id(), lid = gl_LocalInvocationID.x;
    uint me = i < count ? i : 0u;  // invocations past the end still stage tiles (barriers)
    vec3 xi = LOAD(pos, me), vi = LOAD(vel, me);
    vec3 f = vec3(0.0);
    uint k = 0u;
    for (uint base = 0u; base < count; base += uint(LOCAL_SIZE)) {
        uint j = base + lid;
        if (j < count) {
            tile_x[lid] = vec4(LOAD(pos, j), 0.0);
            tile_v[lid] = vec4(LOAD(vel, j), 0.0);
        }
        barrier();
        uint m = min(uint(LOCAL_SIZE), count - base);
        for (uint t = 0u; t < m; ++t) {
            vec3 d = tile_x[t].xyz - xi;
            float d2 = dot(d, d);
            if (near(d2)) touch(d, d2, tile_v[t].xyz - vi, f, k);
        }
        barrier();
    }
    if (i < count) finish(i, xi, vi, f, k);
}

// ---- atomic cell lists ------------------------------------------------------------------------
#elif defined(KERNEL_BIN)
layout(std430, binding = 0) readonly buffer Pos { STATE_T pos[]; };
layout(std430, binding = 5) buffer CellCount { uint cell_count[]; };
layout(std430, binding = 6) writeonly buffer CellItems { uint cell_items[]; };
layout(std430, binding = 7) buffer Overflow { uint overflow[]; };

void main() {
    if (flat_group() >= group_count) return;
    uint i = flat_id();
    if (i >= prm.n) return;
    uint id = cell_id(cell_of(LOAD(pos, i)));
    uint slot = atomicAdd(cell_count[id], 1u);
    if (slot < prm.capacity) cell_items[id * prm.capacity + slot] = i;
    else atomicAdd(overflow[0], 1u);  // reported by the check: never a silent drop
}

#elif defined(KERNEL_CELLS)
layout(std430, binding = 5) readonly buffer CellCount { uint cell_count[]; };
layout(std430, binding = 6) readonly buffer CellItems { uint cell_items[]; };

void main() {
    if (flat_group() >= group_count) return;
    uint i = flat_id();
    if (i >= prm.n) return;
    vec3 xi = LOAD(pos, i), vi = LOAD(vel, i);
    ivec3 c = cell_of(xi);
    int G = prm.grid;
    vec3 f = vec3(0.0);
    uint k = 0u;
    for (int z = max(c.z - 1, 0); z <= min(c.z + 1, G - 1); ++z) {
        for (int y = max(c.y - 1, 0); y <= min(c.y + 1, G - 1); ++y) {
            for (int x = max(c.x - 1, 0); x <= min(c.x + 1, G - 1); ++x) {
                uint id = cell_id(ivec3(x, y, z));
                uint m = min(cell_count[id], prm.capacity);
                for (uint s = 0u; s < m; ++s) {
                    VISIT(cell_items[id * prm.capacity + s], xi, vi, f, k);
                }
            }
        }
    }
    finish(i, xi, vi, f, k);
}

#endif

// ---- sorted grid: the build (the shared stable counting sort) ---------------------------------
#define GRID_POS_T STATE_T
#define GRID_N (prm.n)
#define GRID_CELL(i) cell_id(cell_of(LOAD(pos, i)))
#include "shared/uniform_grid.comp"

// ---- sorted grid: the gather ----------------------------------------------------------------
#if defined(KERNEL_REORDER)
layout(std430, binding = 0) readonly buffer Pos { STATE_T pos[]; };
layout(std430, binding = 1) readonly buffer Vel { STATE_T vel[]; };
layout(std430, binding = 2) writeonly buffer SortedPos { STATE_T sorted_pos[]; };
layout(std430, binding = 3) writeonly buffer SortedVel { STATE_T sorted_vel[]; };
layout(std430, binding = 6) readonly buffer Order { uint order[]; };

void main() {
    if (flat_group() >= group_count) return;
    uint k = flat_id();
    if (k >= prm.n) return;
    uint i = order[k];
    STORE(sorted_pos, k, LOAD(pos, i));
    STORE(sorted_vel, k, LOAD(vel, i));
}

#elif defined(KERNEL_SORTED)
// Invocation k: with REORDERED, the k-th particle in sorted order (pos / vel bound to the sorted
// copies); otherwise particle k, its neighbours through order[]. 9 rows (dz, dy) of cells
// x-1..x+1, each contiguous in sorted order, in the same order either way.
layout(std430, binding = 5) readonly buffer CellStart { uint cell_start[]; };
layout(std430, binding = 6) readonly buffer Order { uint order[]; };

void main() {
    if (flat_group() >= group_count) return;
    uint k = flat_id();
    if (k >= prm.n) return;
    vec3 xi = LOAD(pos, k), vi = LOAD(vel, k);
    ivec3 c = cell_of(xi);
    int G = prm.grid;
    int x0 = max(c.x - 1, 0), x1 = min(c.x + 1, G - 1);
    vec3 f = vec3(0.0);
    uint cnt = 0u;
    for (int z = max(c.z - 1, 0); z <= min(c.z + 1, G - 1); ++z) {
        for (int y = max(c.y - 1, 0); y <= min(c.y + 1, G - 1); ++y) {
            uint row = (uint(z) * uint(G) + uint(y)) * uint(G);
            uint b = cell_start[row + uint(x0)], e = cell_start[row + uint(x1) + 1u];
            for (uint t = b; t < e; ++t) {
#if REORDERED
                uint j = t;
#else
                uint j = order[t];
#endif
                VISIT(j, xi, vi, f, cnt);
            }
        }
    }
#if REORDERED
    finish(order[k], xi, vi, f, cnt);
#else
    finish(k, xi, vi, f, cnt);
#endif
}
#endif
