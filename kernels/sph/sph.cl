// SPH (Müller, Charypar, Gross 2003): one step as two gathers, a density pass then a force +
// integrate pass; the model and its sign convention are stated in gpgpu/workloads/sph/model.py.
// Injected: LOCAL_SIZE (the brute-force tile), SCAN_LOCAL and SCAN_ITEMS (the shared grid build's scan),
// RADIX_BITS and RADIX_ITEMS (grid-radix: digit width, keys per work-item's chunk).
// State: float4 position (w unused on input) and float4 velocity; the density pass writes xr =
// (x, rho) per particle (in the order the variant reads: cell order with reorder), the force pass
// writes x' = (x', rho) and v' = (v', 0) at the particle's own index. Kernels:
//   density_brute, force_brute             tiles of every particle staged in local memory (brute-force)
//   grid_count, scan_blocks, add_offsets, grid_scatter, grid_rank: the shared stable counting sort
//                                          (kernels/shared/uniform_grid.cl)            (grid-counting)
//   reorder                                the state copied into cell order            (grid-counting)
//   density_sorted / _reordered, force_sorted / _reordered   runs of cells in cell order (grid-counting)
//   bin_atomic, density_buckets, force_buckets   fixed-capacity buckets by atomic slots (atomic-buckets)
//   radix_keys, radix_count, radix_scatter (+ the shared scan), radix_cell_start: an LSD radix sort
//                                          of (cell id, index) pairs, then the grid-counting gathers (grid-radix)
// Every gather visits its neighbours in a fixed order and writes its own particle: bit-deterministic
// wherever the neighbour order is (not atomic-buckets' slots).

typedef struct {
    uint n;
    int gx, gy, gz;
    int reach;
    uint walls, write_counts, capacity;
    float h, h2, c6, cs, cv, k, rho0, dt, inv_cell;
    float grav_x, grav_y, grav_z, lo_x, lo_y, lo_z, hi_x, hi_y, hi_z, e;
    uint morton;  // cell ids in Morton order (else row-major)
    uint mask_x, mask_y, mask_z, pad0;  // the bits of a Morton id that are x's, y's and z's
} Params;

// Helpers forced inline, and the hot paths spell out dot, min, max, clamp and floor: PoCL 3.0
// calls its builtins out of line, a call per neighbour candidate.
#define INLINE static inline __attribute__((always_inline))
#define PARAMS __constant const Params*
#define MIN(a, b) ((a) < (b) ? (a) : (b))
#define MAX(a, b) ((a) > (b) ? (a) : (b))
#define DOT3(a, b) ((a).x * (b).x + (a).y * (b).y + (a).z * (b).z)

// ---- the grid -------------------------------------------------------------------------------
// clamp(floor((p - lo) / cell), 0, G - 1): q clamped first (a NaN lands on 0), so truncation is the floor
INLINE int cell_coord(float p, float lo, int g, PARAMS P) {
    float q = (p - lo) * P->inv_cell, top = (float)(g - 1);
    q = q >= 0.0f ? q : 0.0f;
    return (int)(q <= top ? q : top);
}

INLINE int3 cell_of(float3 x, PARAMS P) {
    return (int3)(cell_coord(x.x, P->lo_x, P->gx, P), cell_coord(x.y, P->lo_y, P->gy, P),
                  cell_coord(x.z, P->lo_z, P->gz, P));
}

// A cell id is the sum of three axis codes: row-major x, y G_x, z G_x G_y; Morton the axis's bits
// deposited at its mask's bits (model.morton_masks says which). Bit k of v to the k-th set bit of
// mask (a software pdep):
INLINE uint deposit_bits(uint v, uint mask) {
    uint out = 0u;
    for (uint m = mask; m != 0u; m &= m - 1u, v >>= 1) out |= (v & 1u) ? (m & (~m + 1u)) : 0u;
    return out;
}

INLINE uint axis_code(int c, uint mask, uint stride, PARAMS P) {
    return P->morton ? deposit_bits((uint)c, mask) : (uint)c * stride;
}

// the code of the next cell along an axis (Morton: a masked increment carries through the other
// axes' bits)
INLINE uint next_code(uint code, uint mask, uint stride, PARAMS P) {
    return P->morton ? ((code | ~mask) + 1u) & mask : code + stride;
}

INLINE uint cell_id(int3 c, PARAMS P) {
    return axis_code(c.x, P->mask_x, 1u, P) + axis_code(c.y, P->mask_y, (uint)P->gx, P)
        + axis_code(c.z, P->mask_z, (uint)P->gx * (uint)P->gy, P);
}

// ---- the model --------------------------------------------------------------------------------
// density: poly6 without its constant, the particle itself included (d2 = 0)
#define DENSITY_TERM(d2, P, rho, cnt) do { \
        if ((d2) < (P)->h2) { float q_ = (P)->h2 - (d2); (rho) += q_ * q_ * q_; (cnt) += 1u; } \
    } while (0)

// force of neighbour j (d = x_j - x_i, its rho_j and v_j) on i with pressure p_i: the pressure sum
// gathers (p_i + p_j) / (2 rho_j) (h - r)^2 d / r, the viscosity sum (h - r) / rho_j (v_j - v_i).
// A pair at distance 0 (i itself) has no direction and adds nothing.
INLINE void force_term(float3 d, float rho_j, float3 v_j, float3 v_i, float p_i, PARAMS P,
                       float3* fp, float3* fv) {
    float d2 = DOT3(d, d);
    if (d2 < P->h2 && d2 > 0.0f) {
        float r = sqrt(d2);
        float hr = P->h - r;
        float p_j = P->k * (rho_j - P->rho0);
        float s = (p_i + p_j) / (2.0f * rho_j) * (hr * hr / r);
        *fp += s * d;
        *fv += (hr / rho_j) * (v_j - v_i);
    }
}

// a = (-cs fp + cv fv) / rho + g, v' = v + dt a, x' = x + dt v', then the box; stored at i
INLINE void finish(uint i, float3 x, float3 v, float rho, float3 fp, float3 fv, PARAMS P,
                   __global float4* pos_out, __global float4* vel_out) {
    float3 g = (float3)(P->grav_x, P->grav_y, P->grav_z);
    float3 a = (P->cv * fv - P->cs * fp) / rho + g;
    float3 v1 = v + P->dt * a;
    float3 x1 = x + P->dt * v1;
    if (P->walls) {
        float e = P->e;
        if (x1.x < P->lo_x) { x1.x = P->lo_x; v1.x *= -e; } else if (x1.x > P->hi_x) { x1.x = P->hi_x; v1.x *= -e; }
        if (x1.y < P->lo_y) { x1.y = P->lo_y; v1.y *= -e; } else if (x1.y > P->hi_y) { x1.y = P->hi_y; v1.y *= -e; }
        if (x1.z < P->lo_z) { x1.z = P->lo_z; v1.z *= -e; } else if (x1.z > P->hi_z) { x1.z = P->hi_z; v1.z *= -e; }
    }
    pos_out[i] = (float4)(x1, rho);
    vel_out[i] = (float4)(v1, 0.0f);
}

// ---- brute force ------------------------------------------------------------------------------
__kernel __attribute__((reqd_work_group_size(LOCAL_SIZE, 1, 1)))
void density_brute(__constant Params* prm, __global const float4* pos, __global float4* xr,
                   __global uint* counts) {
    PARAMS P = prm;
    __local float4 tile[LOCAL_SIZE];
    uint n = P->n, i = get_global_id(0), lid = get_local_id(0);
    float3 xi = pos[i < n ? i : 0].xyz;  // work-items past the end still stage tiles (barriers)
    float rho = 0.0f;
    uint cnt = 0;
    for (uint base = 0; base < n; base += LOCAL_SIZE) {
        if (base + lid < n) tile[lid] = pos[base + lid];
        barrier(CLK_LOCAL_MEM_FENCE);
        uint m = MIN((uint)LOCAL_SIZE, n - base);
        for (uint t = 0; t < m; ++t) {
            float3 d = tile[t].xyz - xi;
            float d2 = DOT3(d, d);
            DENSITY_TERM(d2, P, rho, cnt);
        }
        barrier(CLK_LOCAL_MEM_FENCE);
    }
    if (i < n) {
        xr[i] = (float4)(xi, P->c6 * rho);
        if (P->write_counts) counts[i] = cnt;
    }
}

__kernel __attribute__((reqd_work_group_size(LOCAL_SIZE, 1, 1)))
void force_brute(__constant Params* prm, __global const float4* xr, __global const float4* vel,
                 __global float4* pos_out, __global float4* vel_out) {
    PARAMS P = prm;
    __local float4 tile_x[LOCAL_SIZE];
    __local float4 tile_v[LOCAL_SIZE];
    uint n = P->n, i = get_global_id(0), lid = get_local_id(0);
    uint me = i < n ? i : 0;
    float4 own = xr[me];
    float3 xi = own.xyz, vi = vel[me].xyz;
    float pi = P->k * (own.w - P->rho0);
    float3 fp = (float3)(0.0f), fv = (float3)(0.0f);
    for (uint base = 0; base < n; base += LOCAL_SIZE) {
        if (base + lid < n) {
            tile_x[lid] = xr[base + lid];
            tile_v[lid] = vel[base + lid];
        }
        barrier(CLK_LOCAL_MEM_FENCE);
        uint m = MIN((uint)LOCAL_SIZE, n - base);
        for (uint t = 0; t < m; ++t) {
            float4 o = tile_x[t];
            force_term(o.xyz - xi, o.w, tile_v[t].xyz, vi, pi, P, &fp, &fv);
        }
        barrier(CLK_LOCAL_MEM_FENCE);
    }
    if (i < n) finish(i, xi, vi, own.w, fp, fv, P, pos_out, vel_out);
}

// ---- grid-counting: the build (the shared stable counting sort) --------------------------------
#define GRID_PARAMS Params
#define GRID_POS_T float4
#define GRID_N(P) ((P)->n)
#define GRID_CELL(P, pos, i) cell_id(cell_of((pos)[i].xyz, P), P)
#include "shared/uniform_grid.cl"

__kernel void reorder(__constant Params* prm, __global const float4* pos, __global const float4* vel,
                      __global const uint* order, __global float4* sorted_pos, __global float4* sorted_vel) {
    uint k = get_global_id(0);
    if (k >= prm->n) return;
    uint i = order[k];
    sorted_pos[k] = pos[i];
    sorted_vel[k] = vel[i];
}

// ---- grid-counting: the gathers ----------------------------------------------------------------
// Work-item k: with `reordered`, the k-th particle in cell order (state sorted, neighbours at their
// sorted index t); otherwise particle k (neighbours through order[t]). The searched cells are
// visited in (z, y, x) order as runs contiguous in the sorted order: in row-major order a row of
// cells x-R..x+R is one run, in Morton order every cell is its own.
#define ROWS_BEGIN(P, c) \
    int R_ = (P)->reach; \
    int x0_ = MAX((c).x - R_, 0), x1_ = MIN((c).x + R_, (P)->gx - 1); \
    int y0_ = MAX((c).y - R_, 0), y1_ = MIN((c).y + R_, (P)->gy - 1); \
    int z0_ = MAX((c).z - R_, 0), z1_ = MIN((c).z + R_, (P)->gz - 1); \
    int span_ = (P)->morton ? 1 : x1_ - x0_ + 1; \
    uint sy_ = (uint)(P)->gx, sz_ = (uint)(P)->gx * (uint)(P)->gy; \
    uint x_first_ = axis_code(x0_, (P)->mask_x, 1u, P), y_first_ = axis_code(y0_, (P)->mask_y, sy_, P); \
    uint zc_ = axis_code(z0_, (P)->mask_z, sz_, P); \
    for (int z_ = z0_; z_ <= z1_; ++z_, zc_ = next_code(zc_, (P)->mask_z, sz_, P)) { \
        uint yc_ = y_first_; \
        for (int y_ = y0_; y_ <= y1_; ++y_, yc_ = next_code(yc_, (P)->mask_y, sy_, P)) { \
            uint xc_ = x_first_; \
            for (int x_ = x0_; x_ <= x1_; x_ += span_, xc_ = next_code(xc_, (P)->mask_x, 1u, P)) { \
                uint first_ = xc_ + yc_ + zc_; \
                uint b_ = cell_start[first_], e_ = cell_start[first_ + (uint)span_]; \
                for (uint t = b_; t < e_; ++t) {
#define ROWS_END }}}}

INLINE void density_rows(const bool reordered, uint k, PARAMS P, __global const float4* pos,
                         __global const uint* order, __global const uint* cell_start, __global float4* xr,
                         __global uint* counts) {
    float3 xi = pos[k].xyz;
    int3 c = cell_of(xi, P);
    float rho = 0.0f;
    uint cnt = 0;
    ROWS_BEGIN(P, c)
        uint j = reordered ? t : order[t];
        float3 d = pos[j].xyz - xi;
        float d2 = DOT3(d, d);
        DENSITY_TERM(d2, P, rho, cnt);
    ROWS_END
    xr[k] = (float4)(xi, P->c6 * rho);
    if (P->write_counts) counts[reordered ? order[k] : k] = cnt;
}

INLINE void force_rows(const bool reordered, uint k, PARAMS P, __global const float4* xr,
                       __global const float4* vel, __global const uint* order, __global const uint* cell_start,
                       __global float4* pos_out, __global float4* vel_out) {
    float4 own = xr[k];
    float3 xi = own.xyz, vi = vel[k].xyz;
    float pi = P->k * (own.w - P->rho0);
    int3 c = cell_of(xi, P);
    float3 fp = (float3)(0.0f), fv = (float3)(0.0f);
    ROWS_BEGIN(P, c)
        uint j = reordered ? t : order[t];
        float4 o = xr[j];
        force_term(o.xyz - xi, o.w, vel[j].xyz, vi, pi, P, &fp, &fv);
    ROWS_END
    finish(reordered ? order[k] : k, xi, vi, own.w, fp, fv, P, pos_out, vel_out);
}

__kernel void density_sorted(__constant Params* prm, __global const float4* pos, __global const uint* order,
                             __global const uint* cell_start, __global float4* xr, __global uint* counts) {
    uint k = get_global_id(0);
    if (k < prm->n) density_rows(false, k, prm, pos, order, cell_start, xr, counts);
}

__kernel void density_reordered(__constant Params* prm, __global const float4* pos, __global const uint* order,
                                __global const uint* cell_start, __global float4* xr, __global uint* counts) {
    uint k = get_global_id(0);
    if (k < prm->n) density_rows(true, k, prm, pos, order, cell_start, xr, counts);
}

__kernel void force_sorted(__constant Params* prm, __global const float4* xr, __global const float4* vel,
                           __global const uint* order, __global const uint* cell_start,
                           __global float4* pos_out, __global float4* vel_out) {
    uint k = get_global_id(0);
    if (k < prm->n) force_rows(false, k, prm, xr, vel, order, cell_start, pos_out, vel_out);
}

__kernel void force_reordered(__constant Params* prm, __global const float4* xr, __global const float4* vel,
                              __global const uint* order, __global const uint* cell_start,
                              __global float4* pos_out, __global float4* vel_out) {
    uint k = get_global_id(0);
    if (k < prm->n) force_rows(true, k, prm, xr, vel, order, cell_start, pos_out, vel_out);
}

// ---- atomic-buckets ---------------------------------------------------------------------------
__kernel void bin_atomic(__constant Params* prm, __global const float4* pos, volatile __global uint* count,
                         __global uint* items, volatile __global uint* overflow) {
    PARAMS P = prm;
    uint i = get_global_id(0);
    if (i >= P->n) return;
    uint id = cell_id(cell_of(pos[i].xyz, P), P);
    uint slot = atomic_inc(&count[id]);
    if (slot < P->capacity) items[id * P->capacity + slot] = i;
    else atomic_inc(overflow);  // reported by the check: never a silent drop
}

#define BUCKETS_BEGIN(P, c) \
    int R_ = (P)->reach; \
    for (int z_ = MAX((c).z - R_, 0); z_ <= MIN((c).z + R_, (P)->gz - 1); ++z_) { \
        for (int y_ = MAX((c).y - R_, 0); y_ <= MIN((c).y + R_, (P)->gy - 1); ++y_) { \
            for (int x_ = MAX((c).x - R_, 0); x_ <= MIN((c).x + R_, (P)->gx - 1); ++x_) { \
                uint id_ = cell_id((int3)(x_, y_, z_), P); \
                uint m_ = MIN(count[id_], (P)->capacity); \
                for (uint s_ = 0; s_ < m_; ++s_) { \
                    uint j = items[id_ * (P)->capacity + s_];
#define BUCKETS_END }}}}

__kernel void density_buckets(__constant Params* prm, __global const float4* pos, __global const uint* count,
                              __global const uint* items, __global float4* xr, __global uint* counts) {
    PARAMS P = prm;
    uint i = get_global_id(0);
    if (i >= P->n) return;
    float3 xi = pos[i].xyz;
    int3 c = cell_of(xi, P);
    float rho = 0.0f;
    uint cnt = 0;
    BUCKETS_BEGIN(P, c)
        float3 d = pos[j].xyz - xi;
        float d2 = DOT3(d, d);
        DENSITY_TERM(d2, P, rho, cnt);
    BUCKETS_END
    xr[i] = (float4)(xi, P->c6 * rho);
    if (P->write_counts) counts[i] = cnt;
}

__kernel void force_buckets(__constant Params* prm, __global const float4* xr, __global const float4* vel,
                            __global const uint* count, __global const uint* items,
                            __global float4* pos_out, __global float4* vel_out) {
    PARAMS P = prm;
    uint i = get_global_id(0);
    if (i >= P->n) return;
    float4 own = xr[i];
    float3 xi = own.xyz, vi = vel[i].xyz;
    float pi = P->k * (own.w - P->rho0);
    int3 c = cell_of(xi, P);
    float3 fp = (float3)(0.0f), fv = (float3)(0.0f);
    BUCKETS_BEGIN(P, c)
        float4 o = xr[j];
        force_term(o.xyz - xi, o.w, vel[j].xyz, vi, pi, P, &fp, &fv);
    BUCKETS_END
    finish(i, xi, vi, own.w, fp, fv, P, pos_out, vel_out);
}

// ---- grid-radix: the uniform grid by an LSD radix sort of (cell id, index) pairs ----------------
// RADIX_BITS-bit digits, one pass per digit of the largest cell id. Each work-item owns a
// contiguous chunk of RADIX_ITEMS keys (chunk c = keys c * RADIX_ITEMS ...): it counts its digits
// (hist[digit * chunks + c], digit-major), the shared exclusive scan turns the counts into every
// (digit, chunk)'s first slot, and the work-item scatters its chunk in order from those slots:
// stable, since chunks are visited in order within a digit. Then cell_start from the sorted keys.
#ifdef RADIX_BITS  // injected by the host with RADIX_ITEMS
#define RADIX_DIGITS (1 << RADIX_BITS)

__kernel void radix_keys(__constant Params* prm, __global const float4* pos, __global uint* keys,
                         __global uint* values) {
    uint i = get_global_id(0);
    if (i >= prm->n) return;
    keys[i] = cell_id(cell_of(pos[i].xyz, prm), prm);
    values[i] = i;
}

__kernel void radix_count(__constant Params* prm, __global const uint* keys, __global uint* hist,
                          const uint shift, const uint chunks) {
    uint c = get_global_id(0);
    if (c >= chunks) return;
    uint count[RADIX_DIGITS];
    for (uint d = 0; d < RADIX_DIGITS; ++d) count[d] = 0;
    uint b = c * RADIX_ITEMS, e = MIN(b + RADIX_ITEMS, prm->n);
    for (uint t = b; t < e; ++t) count[(keys[t] >> shift) & (RADIX_DIGITS - 1)] += 1;
    for (uint d = 0; d < RADIX_DIGITS; ++d) hist[d * chunks + c] = count[d];
}

__kernel void radix_scatter(__constant Params* prm, __global const uint* keys, __global const uint* values,
                            __global const uint* offsets, __global uint* keys_out, __global uint* values_out,
                            const uint shift, const uint chunks) {
    uint c = get_global_id(0);
    if (c >= chunks) return;
    uint slot[RADIX_DIGITS];
    for (uint d = 0; d < RADIX_DIGITS; ++d) slot[d] = offsets[d * chunks + c];
    uint b = c * RADIX_ITEMS, e = MIN(b + RADIX_ITEMS, prm->n);
    for (uint t = b; t < e; ++t) {
        uint key = keys[t], d = (key >> shift) & (RADIX_DIGITS - 1);
        uint at = slot[d]++;
        keys_out[at] = key;
        values_out[at] = values[t];
    }
}

// cell_start[c] = the first sorted position whose key is >= c (cells + 1 entries, the last n): a
// binary search per cell, parallel over the cells (a fill between neighbouring keys would leave the
// long runs of empty cells of a sparse box to single work-items).
__kernel void radix_cell_start(__constant Params* prm, __global const uint* keys, __global uint* cell_start,
                               const uint cells) {
    uint c = get_global_id(0);
    if (c > cells) return;
    uint lo = 0, hi = prm->n;
    while (lo < hi) {
        uint mid = lo + ((hi - lo) >> 1);
        if (keys[mid] < c) lo = mid + 1; else hi = mid;
    }
    cell_start[c] = lo;
}
#endif  // RADIX_BITS
