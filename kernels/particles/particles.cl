// Particles: one DEM step (gravity, wind drag, contact forces, walls, sphere collider); the model
// is stated in gpgpu/workloads/particles/__init__.py.
// Injected: SOA (0: float4 position / velocity, w unused; 1: x, y, z planes of n floats each),
// LOCAL_SIZE (the brute-force tile), SCAN_LOCAL (a power of two) and SCAN_ITEMS (the counting
// sort's scan block is SCAN_LOCAL x SCAN_ITEMS values).
// Every kernel reads the step's constants from one parameter block in constant memory (the CUDA
// sample's __constant__ SimParams; the struct is geometry.PARAM_FIELDS, all 4-byte fields). Kernels:
//   collide_brute       gather over all particles, tiles staged in local memory     (brute-force)
//   bin_atomic          slot = atomic_inc(count[cell]); cell list or overflow count   (atomic-cells)
//   collide_cells       gather over the 27 cells' lists                              (atomic-cells)
//   grid_count, scan_blocks, add_offsets, grid_scatter, grid_rank: the sorted grid's build, a
//                       stable counting sort shared with sph (kernels/shared/uniform_grid.cl)
//   reorder             positions / velocities copied into sorted order              (sorted-grid, reorder)
//   collide_sorted, collide_reordered   gather over 9 rows of 3 cells in sorted order (sorted-grid)
// Every gather visits its neighbours in a fixed order and writes its own particle: the result is
// bit-deterministic wherever the neighbour order is (not atomic-cells' slots).

typedef struct {
    uint n;
    int grid;
    uint capacity;
    uint write_counts;
    uint walls;
    uint collider;
    uint pad0, pad1;
    float dt, radius, diam, diam2, inv_diam, half_g, limit, drag;
    float spring, damping, shear, restitution, col_r, pad2, pad3, pad4;
    float gx, gy, gz, wx, wy, wz, cx, cy, cz;
} Params;

#if SOA
typedef float STATE_T;
#define LOAD(b, i, n) ((float3)((b)[i], (b)[(n) + (i)], (b)[2 * (n) + (i)]))
#define STORE(b, i, n, v) do { float3 v_ = (v); (b)[i] = v_.x; (b)[(n) + (i)] = v_.y; (b)[2 * (n) + (i)] = v_.z; } while (0)
#else
typedef float4 STATE_T;
#define LOAD(b, i, n) ((b)[i].xyz)
#define STORE(b, i, n, v) ((b)[i] = (float4)((v), 0.0f))
#endif

// Helpers are forced inline, and the hot paths spell out dot, min, max and floor: PoCL 3.0 calls
// its builtins (dot, floor, clamp, min, max) out of line, a call per neighbour candidate.
#define INLINE static inline __attribute__((always_inline))
#define PARAMS __constant const Params*
#define MIN(a, b) ((a) < (b) ? (a) : (b))
#define MAX(a, b) ((a) > (b) ? (a) : (b))
#define DOT3(a, b) ((a).x * (b).x + (a).y * (b).y + (a).z * (b).z)

// ---- the model ------------------------------------------------------------------------------
// clamp(floor(q), 0, G - 1) with q = (p + 1) G / 2: q is clamped to [0, G - 1] first (a NaN lands
// on 0), so truncation is the floor and no conversion leaves the int range.
INLINE int cell_coord(float p, PARAMS P) {
    float q = (p + 1.0f) * P->half_g, top = (float)(P->grid - 1);
    q = q >= 0.0f ? q : 0.0f;
    return (int)(q <= top ? q : top);
}

INLINE int3 cell_of(float3 x, PARAMS P) {
    return (int3)(cell_coord(x.x, P), cell_coord(x.y, P), cell_coord(x.z, P));
}

INLINE uint cell_id(int3 c, int grid) {
    return ((uint)c.z * (uint)grid + (uint)c.y) * (uint)grid + (uint)c.x;
}

// The force on i from j once they touch: d = x_j - x_i with 0 < d2 = |d|^2 < (2r)^2, v_rel = v_j - v_i;
// added to *f, *k counts the contacts. Callers test the distance first (`near`) and load v_j only
// for a contact: most candidates of a grid walk are not one.
INLINE bool near(float d2, PARAMS P) {
    return d2 < P->diam2 && d2 > 0.0f;  // a pair at distance 0 (i itself) has no normal and no force
}

INLINE void touch(float3 d, float d2, float3 vrel, PARAMS P, float3* f, uint* k) {
    float dist = sqrt(d2);
    float3 nrm = d / dist;
    float delta = P->diam - dist;
    float3 vt = vrel - DOT3(vrel, nrm) * nrm;
    // damping and shear scale with the overlap fraction: continuous at first touch
    *f += (delta * P->inv_diam) * (P->damping * vrel + P->shear * vt) - (P->spring * delta) * nrm;
    *k += 1u;
}

// Neighbour j (global memory): the distance test on its position, its velocity only on contact.
#define VISIT(pos, vel, j, n, xi, vi, P, f, k) do { \
        float3 d_ = LOAD(pos, j, n) - (xi); \
        float d2_ = DOT3(d_, d_); \
        if (near(d2_, P)) touch(d_, d2_, LOAD(vel, j, n) - (vi), P, f, k); \
    } while (0)

// Semi-implicit Euler from the input state, then the walls, then the collider; stores particle i.
INLINE void finish(uint i, float3 xi, float3 vi, float3 f, uint k, PARAMS P,
                   __global STATE_T* pos_out, __global STATE_T* vel_out, __global uint* counts) {
    float3 g = (float3)(P->gx, P->gy, P->gz), w = (float3)(P->wx, P->wy, P->wz);
    float3 v = vi + P->dt * (g + P->drag * (w - vi) + f);
    float3 x = xi + P->dt * v;
    float e = P->restitution;
    if (P->walls) {
        float lim = P->limit;
        if (x.x > lim) { x.x = lim; v.x *= -e; } else if (x.x < -lim) { x.x = -lim; v.x *= -e; }
        if (x.y > lim) { x.y = lim; v.y *= -e; } else if (x.y < -lim) { x.y = -lim; v.y *= -e; }
        if (x.z > lim) { x.z = lim; v.z *= -e; } else if (x.z < -lim) { x.z = -lim; v.z *= -e; }
    }
    if (P->collider) {
        float3 c = (float3)(P->cx, P->cy, P->cz);
        float3 dc = x - c;
        float dist = sqrt(DOT3(dc, dc));
        if (dist < P->col_r && dist > 0.0f) {
            float3 nrm = dc / dist;
            x = c + nrm * P->col_r;
            float vn = DOT3(v, nrm);
            if (vn < 0.0f) v -= ((1.0f + e) * vn) * nrm;  // reflect only what moves inward
        }
    }
    STORE(pos_out, i, P->n, x);
    STORE(vel_out, i, P->n, v);
    if (P->write_counts) counts[i] = k;
}

// ---- brute force ------------------------------------------------------------------------------
__kernel __attribute__((reqd_work_group_size(LOCAL_SIZE, 1, 1)))
void collide_brute(__constant Params* prm, __global const STATE_T* pos, __global const STATE_T* vel,
                   __global STATE_T* pos_out, __global STATE_T* vel_out, __global uint* counts) {
    PARAMS P = prm;
    __local float4 tile_x[LOCAL_SIZE];
    __local float4 tile_v[LOCAL_SIZE];
    uint n = P->n, i = get_global_id(0), lid = get_local_id(0);
    uint me = i < n ? i : 0;  // work-items past the end still stage tiles (barriers)
    float3 xi = LOAD(pos, me, n), vi = LOAD(vel, me, n);
    float3 f = (float3)(0.0f);
    uint k = 0;
    for (uint base = 0; base < n; base += LOCAL_SIZE) {
        uint j = base + lid;
        if (j < n) {
            tile_x[lid] = (float4)(LOAD(pos, j, n), 0.0f);
            tile_v[lid] = (float4)(LOAD(vel, j, n), 0.0f);
        }
        barrier(CLK_LOCAL_MEM_FENCE);
        uint m = MIN((uint)LOCAL_SIZE, n - base);
        for (uint t = 0; t < m; ++t) {
            float3 d = tile_x[t].xyz - xi;
            float d2 = DOT3(d, d);
            if (near(d2, P)) touch(d, d2, tile_v[t].xyz - vi, P, &f, &k);
        }
        barrier(CLK_LOCAL_MEM_FENCE);
    }
    if (i < n) finish(i, xi, vi, f, k, P, pos_out, vel_out, counts);
}

// ---- atomic cell lists ------------------------------------------------------------------------
__kernel void bin_atomic(__constant Params* prm, __global const STATE_T* pos, volatile __global uint* count,
                         __global uint* items, volatile __global uint* overflow) {
    PARAMS P = prm;
    uint i = get_global_id(0);
    if (i >= P->n) return;
    uint id = cell_id(cell_of(LOAD(pos, i, P->n), P), P->grid);
    uint slot = atomic_inc(&count[id]);
    if (slot < P->capacity) items[id * P->capacity + slot] = i;
    else atomic_inc(overflow);  // reported by the check: never a silent drop
}

__kernel void collide_cells(__constant Params* prm, __global const STATE_T* pos, __global const STATE_T* vel,
                            __global STATE_T* pos_out, __global STATE_T* vel_out, __global uint* counts,
                            __global const uint* count, __global const uint* items) {
    PARAMS P = prm;
    uint n = P->n, i = get_global_id(0);
    if (i >= n) return;
    float3 xi = LOAD(pos, i, n), vi = LOAD(vel, i, n);
    int3 c = cell_of(xi, P);
    int G = P->grid;
    float3 f = (float3)(0.0f);
    uint k = 0;
    for (int z = MAX(c.z - 1, 0); z <= MIN(c.z + 1, G - 1); ++z) {
        for (int y = MAX(c.y - 1, 0); y <= MIN(c.y + 1, G - 1); ++y) {
            for (int x = MAX(c.x - 1, 0); x <= MIN(c.x + 1, G - 1); ++x) {
                uint id = cell_id((int3)(x, y, z), G);
                uint m = MIN(count[id], P->capacity);
                for (uint s = 0; s < m; ++s) {
                    uint j = items[id * P->capacity + s];
                    VISIT(pos, vel, j, n, xi, vi, P, &f, &k);
                }
            }
        }
    }
    finish(i, xi, vi, f, k, P, pos_out, vel_out, counts);
}

// ---- sorted grid: the build (the shared stable counting sort) ---------------------------------
#define GRID_PARAMS Params
#define GRID_POS_T STATE_T
#define GRID_N(P) ((P)->n)
#define GRID_CELL(P, pos, i) cell_id(cell_of(LOAD(pos, i, (P)->n), P), (P)->grid)
#include "shared/uniform_grid.cl"

// ---- sorted grid: the gather ----------------------------------------------------------------
__kernel void reorder(__constant Params* prm, __global const STATE_T* pos, __global const STATE_T* vel,
                      __global const uint* order, __global STATE_T* sorted_pos, __global STATE_T* sorted_vel) {
    uint n = prm->n, k = get_global_id(0);
    if (k >= n) return;
    uint i = order[k];
    STORE(sorted_pos, k, n, LOAD(pos, i, n));
    STORE(sorted_vel, k, n, LOAD(vel, i, n));
}

// Work-item k: with `reordered`, the k-th particle in sorted order (pos / vel sorted, neighbours
// read at their sorted index); otherwise particle k (neighbours through order[]). The 27 cells are
// 9 rows (dz, dy) of cells x-1..x+1, contiguous in sorted order; visited in the same order both ways.
INLINE void gather_sorted(const bool reordered, uint k, PARAMS P, __global const STATE_T* pos,
                          __global const STATE_T* vel, __global STATE_T* pos_out, __global STATE_T* vel_out,
                          __global uint* counts, __global const uint* order, __global const uint* cell_start) {
    uint n = P->n;
    float3 xi = LOAD(pos, k, n), vi = LOAD(vel, k, n);
    int3 c = cell_of(xi, P);
    int G = P->grid;
    int x0 = MAX(c.x - 1, 0), x1 = MIN(c.x + 1, G - 1);
    float3 f = (float3)(0.0f);
    uint cnt = 0;
    for (int z = MAX(c.z - 1, 0); z <= MIN(c.z + 1, G - 1); ++z) {
        for (int y = MAX(c.y - 1, 0); y <= MIN(c.y + 1, G - 1); ++y) {
            uint row = ((uint)z * (uint)G + (uint)y) * (uint)G;
            uint b = cell_start[row + x0], e = cell_start[row + x1 + 1];
            for (uint t = b; t < e; ++t) {
                uint j = reordered ? t : order[t];
                VISIT(pos, vel, j, n, xi, vi, P, &f, &cnt);
            }
        }
    }
    finish(reordered ? order[k] : k, xi, vi, f, cnt, P, pos_out, vel_out, counts);
}

__kernel void collide_sorted(__constant Params* prm, __global const STATE_T* pos, __global const STATE_T* vel,
                             __global STATE_T* pos_out, __global STATE_T* vel_out, __global uint* counts,
                             __global const uint* order, __global const uint* cell_start) {
    PARAMS P = prm;
    uint k = get_global_id(0);
    if (k < P->n) gather_sorted(false, k, P, pos, vel, pos_out, vel_out, counts, order, cell_start);
}

__kernel void collide_reordered(__constant Params* prm, __global const STATE_T* sorted_pos,
                                __global const STATE_T* sorted_vel, __global STATE_T* pos_out,
                                __global STATE_T* vel_out, __global uint* counts, __global const uint* order,
                                __global const uint* cell_start) {
    PARAMS P = prm;
    uint k = get_global_id(0);
    if (k < P->n) gather_sorted(true, k, P, sorted_pos, sorted_vel, pos_out, vel_out, counts, order, cell_start);
}
