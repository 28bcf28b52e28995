#version 430
// SPH: one step as a density pass then a force + integrate pass; the GLSL twin of sph.cl (the
// model is stated in gpgpu/workloads/sph/model.py).
// Injected after #version: LOCAL_SIZE, SCAN_LOCAL and SCAN_ITEMS (the shared grid build's scan),
// and one entry: KERNEL_DENSITY_BRUTE, KERNEL_FORCE_BRUTE, KERNEL_REORDER, KERNEL_DENSITY_ROWS,
// KERNEL_FORCE_ROWS (with REORDERED 0: neighbours through order[], 1: the state in cell order),
// KERNEL_BIN, KERNEL_DENSITY_BUCKETS, KERNEL_FORCE_BUCKETS, KERNEL_RADIX_KEYS, KERNEL_RADIX_COUNT,
// KERNEL_RADIX_SCATTER, KERNEL_RADIX_CELL_START (grid-radix, with RADIX_BITS and RADIX_ITEMS), or
// one of the shared build's (KERNEL_GRID_COUNT, KERNEL_SCAN_BLOCKS, KERNEL_ADD_OFFSETS,
// KERNEL_SCATTER, KERNEL_RANK).
// The step's constants come from one uniform block (binding 0), the fields of the OpenCL struct.
// Storage bindings stay in 0..7 (GL's guaranteed minimum):
//   0 pos (or sorted pos), 1 vel (or sorted vel), 2 pos_out / sorted pos, 3 vel_out / sorted vel,
//   4 xr = (x, rho), 5 neighbour counts (debug) / bucket overflow, 6 cell_start / bucket counts,
//   7 order / bucket items; the shared build's entries bind as uniform_grid.comp says.
// GLSL core has no float atomics: every gather writes its own particle.

#if defined(KERNEL_SCAN_BLOCKS) || defined(KERNEL_ADD_OFFSETS)
layout(local_size_x = SCAN_LOCAL) in;
#else
layout(local_size_x = LOCAL_SIZE) in;
#endif

layout(std140, binding = 0) uniform ParamsBlock {
    uint n;
    int gx, gy, gz;
    int reach;
    uint walls, write_counts, capacity;
    float h, h2, c6, cs, cv, k, rho0, dt, inv_cell;
    float grav_x, grav_y, grav_z, lo_x, lo_y, lo_z, hi_x, hi_y, hi_z, e;
    uint morton;  // cell ids in Morton order (else row-major)
    uint mask_x, mask_y, mask_z, pad0;  // the bits of a Morton id that are x's, y's and z's
} prm;

uniform uint group_count;
uniform uint n;

uint flat_group() { return gl_WorkGroupID.y * gl_NumWorkGroups.x + gl_WorkGroupID.x; }
uint flat_id() { return flat_group() * gl_WorkGroupSize.x + gl_LocalInvocationID.x; }

// ---- the grid -------------------------------------------------------------------------------
int cell_coord(float p, float lo, int g) {
    float q = max((p - lo) * prm.inv_cell, 0.0);
    return int(min(q, float(g - 1)));
}

ivec3 cell_of(vec3 x) {
    return ivec3(cell_coord(x.x, prm.lo_x, prm.gx), cell_coord(x.y, prm.lo_y, prm.gy), cell_coord(x.z, prm.lo_z, prm.gz));
}

// A cell id is the sum of three axis codes (sph.cl says how): row-major x, y G_x, z G_x G_y;
// Morton the axis's bits deposited at its mask's bits. Bit k of v to the k-th set bit of mask:
uint deposit_bits(uint v, uint mask) {
    uint out_bits = 0u;
    for (uint m = mask; m != 0u; m &= m - 1u, v >>= 1) out_bits |= (v & 1u) != 0u ? (m & (~m + 1u)) : 0u;
    return out_bits;
}

uint axis_code(int c, uint mask, uint stride) { return prm.morton != 0u ? deposit_bits(uint(c), mask) : uint(c) * stride; }

// the code of the next cell along an axis (Morton: a masked increment)
uint next_code(uint code, uint mask, uint stride) {
    return prm.morton != 0u ? ((code | ~mask) + 1u) & mask : code + stride;
}

uint cell_id(ivec3 c) {
    return axis_code(c.x, prm.mask_x, 1u) + axis_code(c.y, prm.mask_y, uint(prm.gx))
        + axis_code(c.z, prm.mask_z, uint(prm.gx) * uint(prm.gy));
}

// ---- the model --------------------------------------------------------------------------------
void density_term(float d2, inout float rho, inout uint cnt) {
    if (d2 < prm.h2) {
        float q = prm.h2 - d2;
        rho += q * q * q;
        cnt += 1u;
    }
}

// a pair at distance 0 (i itself) has no direction and adds nothing
void force_term(vec3 d, float rho_j, vec3 v_j, vec3 v_i, float p_i, inout vec3 fp, inout vec3 fv) {
    float d2 = dot(d, d);
    if (d2 < prm.h2 && d2 > 0.0) {
        float r = sqrt(d2);
        float hr = prm.h - r;
        float p_j = prm.k * (rho_j - prm.rho0);
        float s = (p_i + p_j) / (2.0 * rho_j) * (hr * hr / r);
        fp += s * d;
        fv += (hr / rho_j) * (v_j - v_i);
    }
}

#if defined(KERNEL_FORCE_BRUTE) || defined(KERNEL_FORCE_ROWS) || defined(KERNEL_FORCE_BUCKETS)
layout(std430, binding = 1) readonly buffer Vel { vec4 vel[]; };
layout(std430, binding = 2) writeonly buffer PosOut { vec4 pos_out[]; };
layout(std430, binding = 3) writeonly buffer VelOut { vec4 vel_out[]; };
layout(std430, binding = 4) readonly buffer XR { vec4 xr[]; };

void finish(uint i, vec3 x, vec3 v, float rho, vec3 fp, vec3 fv) {
    vec3 a = (prm.cv * fv - prm.cs * fp) / rho + vec3(prm.grav_x, prm.grav_y, prm.grav_z);
    vec3 v1 = v + prm.dt * a;
    vec3 x1 = x + prm.dt * v1;
    if (prm.walls != 0u) {
        vec3 lo = vec3(prm.lo_x, prm.lo_y, prm.lo_z), hi = vec3(prm.hi_x, prm.hi_y, prm.hi_z);
        for (int c = 0; c < 3; ++c) {
            if (x1[c] < lo[c]) { x1[c] = lo[c]; v1[c] *= -prm.e; }
            else if (x1[c] > hi[c]) { x1[c] = hi[c]; v1[c] *= -prm.e; }
        }
    }
    pos_out[i] = vec4(x1, rho);
    vel_out[i] = vec4(v1, 0.0);
}
#endif

#if defined(KERNEL_DENSITY_BRUTE) || defined(KERNEL_DENSITY_ROWS) || defined(KERNEL_DENSITY_BUCKETS)
layout(std430, binding = 0) readonly buffer Pos { vec4 pos[]; };
layout(std430, binding = 4) writeonly buffer XR { vec4 xr[]; };
layout(std430, binding = 5) writeonly buffer Counts { uint counts[]; };
#endif

// ---- brute force ------------------------------------------------------------------------------
#if defined(KERNEL_DENSITY_BRUTE)
shared vec4 tile[LOCAL_SIZE];

void main() {
    if (flat_group() >= group_count) return;
    uint count = prm.n, i = flat_id(), lid = gl_LocalInvocationID.x;
    vec3 xi = pos[i < count ? i : 0u].xyz;  // invocations past the end still stage tiles (barriers)
    float rho = 0.0;
    uint cnt = 0u;
    for (uint base = 0u; base < count; base += uint(LOCAL_SIZE)) {
        if (base + lid < count) tile[lid] = pos[base + lid];
        barrier();
        uint m = min(uint(LOCAL_SIZE), count - base);
        for (uint t = 0u; t < m; ++t) {
            vec3 d = tile[t].xyz - xi;
            density_term(dot(d, d), rho, cnt);
        }
        barrier();
    }
    if (i < count) {
        xr[i] = vec4(xi, prm.c6 * rho);
        if (prm.write_counts != 0u) counts[i] = cnt;
    }
}

#elif defined(KERNEL_FORCE_BRUTE)
shared vec4 tile_x[LOCAL_SIZE];
shared vec4 tile_v[LOCAL_SIZE];

void main() {
    if (flat_group() >= group_count) return;
    uint count = prm.n, i = flat_id(), lid = gl_LocalInvocationID.x;
    uint me = i < count ? i : 0u;
    vec4 own = xr[me];
    vec3 xi = own.xyz, vi = vel[me].xyz;
    float pi = prm.k * (own.w - prm.rho0);
    vec3 fp = vec3(0.0), fv = vec3(0.0);
    for (uint base = 0u; base < count; base += uint(LOCAL_SIZE)) {
        if (base + lid < count) {
            tile_x[lid] = xr[base + lid];
            tile_v[lid] = vel[base + lid];
        }
        barrier();
        uint m = min(uint(LOCAL_SIZE), count - base);
        for (uint t = 0u; t < m; ++t) force_term(tile_x[t].xyz - xi, tile_x[t].w, tile_v[t].xyz, vi, pi, fp, fv);
        barrier();
    }
    if (i < count) finish(i, xi, vi, own.w, fp, fv);
}

#endif

// ---- grid-counting: the build (the shared stable counting sort) --------------------------------
#define GRID_POS_T vec4
#define GRID_N (prm.n)
#define GRID_CELL(i) cell_id(cell_of(pos[i].xyz))
#include "shared/uniform_grid.comp"

#if defined(KERNEL_REORDER)
layout(std430, binding = 0) readonly buffer Pos { vec4 pos[]; };
layout(std430, binding = 1) readonly buffer Vel { vec4 vel[]; };
layout(std430, binding = 2) writeonly buffer SortedPos { vec4 sorted_pos[]; };
layout(std430, binding = 3) writeonly buffer SortedVel { vec4 sorted_vel[]; };
layout(std430, binding = 7) readonly buffer Order { uint order[]; };

void main() {
    if (flat_group() >= group_count) return;
    uint k = flat_id();
    if (k >= prm.n) return;
    uint i = order[k];
    sorted_pos[k] = pos[i];
    sorted_vel[k] = vel[i];
}

// ---- grid-counting: the gathers ----------------------------------------------------------------
// Invocation k: with REORDERED, the k-th particle in cell order (the state bound is the sorted
// copy, neighbours at their sorted index t); otherwise particle k (neighbours through order[t]).
// The searched cells in (z, y, x) order as runs contiguous in the sorted order: a row of cells
// x-R..x+R in row-major order, every cell on its own in Morton order.
#elif defined(KERNEL_DENSITY_ROWS) || defined(KERNEL_FORCE_ROWS)
layout(std430, binding = 6) readonly buffer CellStart { uint cell_start[]; };
layout(std430, binding = 7) readonly buffer Order { uint order[]; };

#if REORDERED
#define NEIGHBOUR(t) (t)
#define OWN_INDEX(k) order[k]
#else
#define NEIGHBOUR(t) order[t]
#define OWN_INDEX(k) (k)
#endif

void main() {
    if (flat_group() >= group_count) return;
    uint k = flat_id();
    if (k >= prm.n) return;
#if defined(KERNEL_DENSITY_ROWS)
    vec3 xi = pos[k].xyz;
    float rho = 0.0;
    uint cnt = 0u;
#else
    vec4 own = xr[k];
    vec3 xi = own.xyz, vi = vel[k].xyz;
    float pi = prm.k * (own.w - prm.rho0);
    vec3 fp = vec3(0.0), fv = vec3(0.0);
#endif
    ivec3 c = cell_of(xi);
    int R = prm.reach;
    int x0 = max(c.x - R, 0), x1 = min(c.x + R, prm.gx - 1);
    int y0 = max(c.y - R, 0), y1 = min(c.y + R, prm.gy - 1);
    int z0 = max(c.z - R, 0), z1 = min(c.z + R, prm.gz - 1);
    int span = prm.morton != 0u ? 1 : x1 - x0 + 1;
    uint sy = uint(prm.gx), sz = uint(prm.gx) * uint(prm.gy);
    uint x_first = axis_code(x0, prm.mask_x, 1u), y_first = axis_code(y0, prm.mask_y, sy);
    uint zc = axis_code(z0, prm.mask_z, sz);
    for (int z = z0; z <= z1; ++z, zc = next_code(zc, prm.mask_z, sz)) {
        uint yc = y_first;
        for (int y = y0; y <= y1; ++y, yc = next_code(yc, prm.mask_y, sy)) {
            uint xc = x_first;
            for (int x = x0; x <= x1; x += span, xc = next_code(xc, prm.mask_x, 1u)) {
                uint first = xc + yc + zc;
                uint b = cell_start[first], e = cell_start[first + uint(span)];
                for (uint t = b; t < e; ++t) {
                    uint j = NEIGHBOUR(t);
#if defined(KERNEL_DENSITY_ROWS)
                    vec3 d = pos[j].xyz - xi;
                    density_term(dot(d, d), rho, cnt);
#else
                    vec4 o = xr[j];
                    force_term(o.xyz - xi, o.w, vel[j].xyz, vi, pi, fp, fv);
#endif
                }
            }
        }
    }
#if defined(KERNEL_DENSITY_ROWS)
    xr[k] = vec4(xi, prm.c6 * rho);
    if (prm.write_counts != 0u) counts[OWN_INDEX(k)] = cnt;
#else
    finish(OWN_INDEX(k), xi, vi, own.w, fp, fv);
#endif
}

// ---- atomic-buckets ---------------------------------------------------------------------------
#elif defined(KERNEL_BIN)
layout(std430, binding = 0) readonly buffer Pos { vec4 pos[]; };
layout(std430, binding = 5) buffer Overflow { uint overflow[]; };
layout(std430, binding = 6) buffer BucketCount { uint bucket_count[]; };
layout(std430, binding = 7) writeonly buffer BucketItems { uint bucket_items[]; };

void main() {
    if (flat_group() >= group_count) return;
    uint i = flat_id();
    if (i >= prm.n) return;
    uint id = cell_id(cell_of(pos[i].xyz));
    uint slot = atomicAdd(bucket_count[id], 1u);
    if (slot < prm.capacity) bucket_items[id * prm.capacity + slot] = i;
    else atomicAdd(overflow[0], 1u);  // reported by the check: never a silent drop
}

#elif defined(KERNEL_DENSITY_BUCKETS) || defined(KERNEL_FORCE_BUCKETS)
layout(std430, binding = 6) readonly buffer BucketCount { uint bucket_count[]; };
layout(std430, binding = 7) readonly buffer BucketItems { uint bucket_items[]; };

void main() {
    if (flat_group() >= group_count) return;
    uint i = flat_id();
    if (i >= prm.n) return;
#if defined(KERNEL_DENSITY_BUCKETS)
    vec3 xi = pos[i].xyz;
    float rho = 0.0;
    uint cnt = 0u;
#else
    vec4 own = xr[i];
    vec3 xi = own.xyz, vi = vel[i].xyz;
    float pi = prm.k * (own.w - prm.rho0);
    vec3 fp = vec3(0.0), fv = vec3(0.0);
#endif
    ivec3 c = cell_of(xi);
    int R = prm.reach;
    for (int z = max(c.z - R, 0); z <= min(c.z + R, prm.gz - 1); ++z) {
        for (int y = max(c.y - R, 0); y <= min(c.y + R, prm.gy - 1); ++y) {
            for (int x = max(c.x - R, 0); x <= min(c.x + R, prm.gx - 1); ++x) {
                uint id = cell_id(ivec3(x, y, z));
                uint m = min(bucket_count[id], prm.capacity);
                for (uint s = 0u; s < m; ++s) {
                    uint j = bucket_items[id * prm.capacity + s];
#if defined(KERNEL_DENSITY_BUCKETS)
                    vec3 d = pos[j].xyz - xi;
                    density_term(dot(d, d), rho, cnt);
#else
                    vec4 o = xr[j];
                    force_term(o.xyz - xi, o.w, vel[j].xyz, vi, pi, fp, fv);
#endif
                }
            }
        }
    }
#if defined(KERNEL_DENSITY_BUCKETS)
    xr[i] = vec4(xi, prm.c6 * rho);
    if (prm.write_counts != 0u) counts[i] = cnt;
#else
    finish(i, xi, vi, own.w, fp, fv);
#endif
}
// ---- grid-radix: the uniform grid by an LSD radix sort of (cell id, index) pairs ----------------
// sph.cl's passes (its comment says why a pass is stable): RADIX_BITS-bit digits, chunks of
// RADIX_ITEMS keys per invocation, digit-major histograms hist[digit * chunks + c], the shared
// scan between count and scatter, then cell_start by a binary search per cell.
// Bindings: keys 0 pos, 4 keys, 5 values; count 4 keys, 5 hist; scatter 4 keys, 5 values,
// 6 offsets, 2 keys out, 3 values out; cell_start 4 sorted keys, 6 cell_start.
#elif defined(KERNEL_RADIX_KEYS)
layout(std430, binding = 0) readonly buffer Pos { vec4 pos[]; };
layout(std430, binding = 4) writeonly buffer Keys { uint keys[]; };
layout(std430, binding = 5) writeonly buffer Values { uint values[]; };

void main() {
    if (flat_group() >= group_count) return;
    uint i = flat_id();
    if (i >= prm.n) return;
    keys[i] = cell_id(cell_of(pos[i].xyz));
    values[i] = i;
}

#elif defined(KERNEL_RADIX_COUNT)
#define RADIX_DIGITS (1 << RADIX_BITS)
layout(std430, binding = 4) readonly buffer Keys { uint keys[]; };
layout(std430, binding = 5) writeonly buffer Hist { uint hist[]; };
uniform uint shift;
uniform uint chunks;

void main() {
    if (flat_group() >= group_count) return;
    uint c = flat_id();
    if (c >= chunks) return;
    uint count[RADIX_DIGITS];
    for (int d = 0; d < RADIX_DIGITS; ++d) count[d] = 0u;
    uint b = c * uint(RADIX_ITEMS), e = min(b + uint(RADIX_ITEMS), prm.n);
    for (uint t = b; t < e; ++t) count[(keys[t] >> shift) & uint(RADIX_DIGITS - 1)] += 1u;
    for (int d = 0; d < RADIX_DIGITS; ++d) hist[uint(d) * chunks + c] = count[d];
}

#elif defined(KERNEL_RADIX_SCATTER)
#define RADIX_DIGITS (1 << RADIX_BITS)
layout(std430, binding = 4) readonly buffer Keys { uint keys[]; };
layout(std430, binding = 5) readonly buffer Values { uint values[]; };
layout(std430, binding = 6) readonly buffer Offsets { uint offsets[]; };
layout(std430, binding = 2) writeonly buffer KeysOut { uint keys_out[]; };
layout(std430, binding = 3) writeonly buffer ValuesOut { uint values_out[]; };
uniform uint shift;
uniform uint chunks;

void main() {
    if (flat_group() >= group_count) return;
    uint c = flat_id();
    if (c >= chunks) return;
    uint slot[RADIX_DIGITS];
    for (int d = 0; d < RADIX_DIGITS; ++d) slot[d] = offsets[uint(d) * chunks + c];
    uint b = c * uint(RADIX_ITEMS), e = min(b + uint(RADIX_ITEMS), prm.n);
    for (uint t = b; t < e; ++t) {
        uint key = keys[t], d = (key >> shift) & uint(RADIX_DIGITS - 1);
        uint at = slot[d];
        slot[d] = at + 1u;
        keys_out[at] = key;
        values_out[at] = values[t];
    }
}

// cell_start[c] = the first sorted position whose key is >= c (cells + 1 entries, the last n)
#elif defined(KERNEL_RADIX_CELL_START)
layout(std430, binding = 4) readonly buffer Keys { uint keys[]; };
layout(std430, binding = 6) writeonly buffer CellStart { uint cell_start[]; };
uniform uint cells;

void main() {
    if (flat_group() >= group_count) return;
    uint c = flat_id();
    if (c > cells) return;
    uint lo = 0u, hi = prm.n;
    while (lo < hi) {
        uint mid = lo + ((hi - lo) >> 1);
        if (keys[mid] < c) lo = mid + 1u; else hi = mid;
    }
    cell_start[c] = lo;
}
#endif
