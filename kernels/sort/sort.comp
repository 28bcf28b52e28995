#version 430
// Binning particles into a uniform grid (sort by cell): the GLSL twin of sort.cl.
// Injected after #version: LOCAL_SIZE (a power of two), ITEMS, BLOCK_ELEMENTS, RADIX_BITS, DIGITS,
// SMALL_CELL, and one entry: KERNEL_CELL_HISTOGRAM, KERNEL_SCAN_BLOCKS,
// KERNEL_ADD_OFFSETS, KERNEL_COUNTING_SCATTER, KERNEL_SORT_SMALL_CELLS, KERNEL_SORT_BIG_CELLS,
// KERNEL_CELL_KEYS, KERNEL_RADIX_HISTOGRAM, KERNEL_RADIX_SCATTER, KERNEL_CELL_BOUNDS, KERNEL_CELL_COUNTS.
// Uniforms: n, group_count (work-groups: the host folds them into a 2-D dispatch, see
// flat_group()), grid, cell_count, origin and inv_cell (the grid), shift and blocks (a radix pass).
// Bindings per entry: see each entry (host: gpgpu/workloads/sort/glsl.py).
// The scan (scan_blocks / add_offsets) is kernels/scan/scan.comp's Blelloch three-phase scan for
// uint, ported.

layout(local_size_x = LOCAL_SIZE) in;

uniform uint n;
uniform uint group_count;
uniform uint grid;
uniform uint cell_count;  // grid^3
uniform float origin;
uniform float inv_cell;
uniform uint shift;
uniform uint blocks;

#define BLOCK BLOCK_ELEMENTS
#define PAD(i) ((i) + ((i) >> 5))  // one shared word in 32 skipped: no bank-aligned stride
#define TILE_WORDS (BLOCK + BLOCK / 32)
#define DIGIT_MASK uint(DIGITS - 1)

uint flat_group() { return gl_WorkGroupID.y * gl_NumWorkGroups.x + gl_WorkGroupID.x; }
uint flat_id() { return flat_group() * uint(LOCAL_SIZE) + gl_LocalInvocationID.x; }

// floor((p - origin) * inv_cell), clamped: a subtraction and a multiplication, each correctly
// rounded; `precise` keeps the compiler from rewriting them, so the ids equal NumPy's float32 ones.
uint axis_cell(float p) {
    precise float v = (p - origin) * inv_cell;
    return uint(clamp(floor(v), 0.0, float(grid - 1u)));
}

uint cell_of(vec4 p) {
    return (axis_cell(p.z) * grid + axis_cell(p.y)) * grid + axis_cell(p.x);
}

#if defined(KERNEL_SCAN_BLOCKS) || defined(KERNEL_RADIX_SCATTER)
shared uint s[LOCAL_SIZE];
shared uint total;

// The exclusive prefix of `value` among the group's invocations (Blelloch); the total to `total`.
uint group_exclusive(uint value, uint lid) {
    s[lid] = value;
    barrier();
    for (uint d = 1u; d < uint(LOCAL_SIZE); d <<= 1) {
        uint i = (lid + 1u) * 2u * d - 1u;
        if (i < uint(LOCAL_SIZE)) s[i] += s[i - d];
        barrier();
    }
    if (lid == 0u) {
        total = s[LOCAL_SIZE - 1];
        s[LOCAL_SIZE - 1] = 0u;
    }
    barrier();
    for (uint d = uint(LOCAL_SIZE) >> 1; d >= 1u; d >>= 1) {
        uint i = (lid + 1u) * 2u * d - 1u;
        if (i < uint(LOCAL_SIZE)) {
            uint left = s[i - d];
            s[i - d] = s[i];
            s[i] += left;
        }
        barrier();
    }
    uint mine = s[lid];
    barrier();
    return mine;
}
#endif

#if defined(KERNEL_CELL_HISTOGRAM)
layout(std430, binding = 0) readonly buffer Pos { vec4 pos[]; };
layout(std430, binding = 1) writeonly buffer Cells { uint cells[]; };
layout(std430, binding = 2) writeonly buffer Rank { uint rank[]; };
layout(std430, binding = 3) buffer Count { uint count[]; };
void main() {
    if (flat_group() >= group_count) return;
    uint i = flat_id();
    if (i >= n) return;
    uint c = cell_of(pos[i]);
    cells[i] = c;
    rank[i] = atomicAdd(count[c], 1u);  // the old count: this particle's slot in its cell
}

#elif defined(KERNEL_SCAN_BLOCKS)
layout(std430, binding = 0) readonly buffer In { uint x[]; };
layout(std430, binding = 1) writeonly buffer Out { uint out_data[]; };
layout(std430, binding = 2) writeonly buffer Sums { uint sums[]; };
shared uint tile[TILE_WORDS];
void main() {
    uint group = flat_group();
    if (group >= group_count) return;
    uint lid = gl_LocalInvocationID.x, base = group * uint(BLOCK);
    for (uint k = 0u; k < uint(ITEMS); ++k) {
        uint i = k * uint(LOCAL_SIZE) + lid;
        tile[PAD(i)] = base + i < n ? x[base + i] : 0u;
    }
    barrier();
    uint run = 0u;
    for (uint k = 0u; k < uint(ITEMS); ++k) {
        uint i = lid * uint(ITEMS) + k;
        uint v = tile[PAD(i)];
        tile[PAD(i)] = run;
        run += v;
    }
    uint prefix = group_exclusive(run, lid);
    for (uint k = 0u; k < uint(ITEMS); ++k) tile[PAD(lid * uint(ITEMS) + k)] += prefix;
    barrier();
    for (uint k = 0u; k < uint(ITEMS); ++k) {
        uint i = k * uint(LOCAL_SIZE) + lid;
        if (base + i < n) out_data[base + i] = tile[PAD(i)];
    }
    if (lid == 0u) sums[group] = total;
}

#elif defined(KERNEL_ADD_OFFSETS)
layout(std430, binding = 1) buffer Out { uint out_data[]; };
layout(std430, binding = 2) readonly buffer Offsets { uint offsets[]; };
void main() {
    if (flat_group() >= group_count) return;
    uint i = flat_id();
    if (i < n) out_data[i] += offsets[i / uint(BLOCK)];
}

#elif defined(KERNEL_COUNTING_SCATTER)
layout(std430, binding = 1) readonly buffer Cells { uint cells[]; };
layout(std430, binding = 2) readonly buffer Rank { uint rank[]; };
layout(std430, binding = 3) readonly buffer CellStart { uint cell_start[]; };
layout(std430, binding = 4) writeonly buffer Order { uint order_data[]; };
void main() {
    if (flat_group() >= group_count) return;
    uint i = flat_id();
    if (i >= n) return;
    order_data[cell_start[cells[i]] + rank[i]] = i;
}

#elif defined(KERNEL_SORT_SMALL_CELLS)
layout(std430, binding = 3) readonly buffer CellStart { uint cell_start[]; };
layout(std430, binding = 4) buffer Order { uint order_data[]; };
layout(std430, binding = 5) writeonly buffer BigList { uint big_list[]; };
layout(std430, binding = 6) buffer BigCount { uint big_count[]; };
// A cell's segment in atomic order -> ascending particle index; longer cells are listed.
void main() {
    if (flat_group() >= group_count) return;
    uint c = flat_id();
    if (c >= cell_count) return;
    uint s0 = cell_start[c], k = cell_start[c + 1u] - s0;
    if (k > uint(SMALL_CELL)) {
        big_list[atomicAdd(big_count[0], 1u)] = c;
        return;
    }
    for (uint j = 1u; j < k; ++j) {  // insertion sort
        uint v = order_data[s0 + j];
        uint m = j;
        while (m > 0u) {  // no load at m - 1 once m is 0, even where lanes run in lockstep
            uint u = order_data[s0 + m - 1u];
            if (u <= v) break;
            order_data[s0 + m] = u;
            --m;
        }
        order_data[s0 + m] = v;
    }
}

#elif defined(KERNEL_SORT_BIG_CELLS)
layout(std430, binding = 3) readonly buffer CellStart { uint cell_start[]; };
layout(std430, binding = 4) coherent buffer Order { uint order_data[]; };
layout(std430, binding = 5) readonly buffer BigList { uint big_list[]; };
layout(std430, binding = 6) readonly buffer BigCount { uint big_count[]; };

void compare_swap(uint i, uint j) {
    uint a = order_data[i], b = order_data[j];
    if (a > b) {
        order_data[i] = b;
        order_data[j] = a;
    }
}

// Each listed cell sorted by one work-group: the all-ascending bitonic network over the next
// power of two, comparators past the end skipped (as sort.cl); the buffer barrier makes each
// step's writes visible to the group before the next.
void main() {
    uint group = flat_group();
    if (group >= group_count) return;
    uint lid = gl_LocalInvocationID.x, listed = big_count[0];
    for (uint j = group; j < listed; j += group_count) {
        uint c = big_list[j];
        uint s0 = cell_start[c], k = cell_start[c + 1u] - s0;
        uint p = 1u;
        while (p < k) p <<= 1;
        for (uint size = 2u; size <= p; size <<= 1) {
            uint half_size = size >> 1;
            for (uint t = lid; t < p / 2u; t += uint(LOCAL_SIZE)) {
                uint blk = t / half_size, off = t % half_size;
                uint i = blk * size + off, m = blk * size + size - 1u - off;
                if (m < k) compare_swap(s0 + i, s0 + m);
            }
            memoryBarrierBuffer();
            barrier();
            for (uint stride = size >> 2; stride > 0u; stride >>= 1) {
                for (uint t = lid; t < p / 2u; t += uint(LOCAL_SIZE)) {
                    uint i = (t / stride) * 2u * stride + t % stride;
                    if (i + stride < k) compare_swap(s0 + i, s0 + i + stride);
                }
                memoryBarrierBuffer();
                barrier();
            }
        }
    }
}

#elif defined(KERNEL_CELL_KEYS)
layout(std430, binding = 0) readonly buffer Pos { vec4 pos[]; };
layout(std430, binding = 1) writeonly buffer Keys { uint keys[]; };
layout(std430, binding = 2) writeonly buffer Values { uint values[]; };
void main() {
    if (flat_group() >= group_count) return;
    uint i = flat_id();
    if (i >= n) return;
    keys[i] = cell_of(pos[i]);
    values[i] = i;
}

#elif defined(KERNEL_RADIX_HISTOGRAM)
layout(std430, binding = 1) readonly buffer Keys { uint keys[]; };
layout(std430, binding = 7) writeonly buffer Hist { uint hist[]; };
#define COUNT_WORDS (DIGITS * LOCAL_SIZE + DIGITS * LOCAL_SIZE / 32)
shared uint counts[COUNT_WORDS];
// Each invocation counts into its own column of the digits x invocations matrix (no atomics),
// then the rows are summed (sort.cl's radix_histogram).
void main() {
    uint b = flat_group();
    if (b >= group_count) return;
    uint lid = gl_LocalInvocationID.x, base = b * uint(BLOCK);
    for (uint d = 0u; d < uint(DIGITS); ++d) counts[PAD(d * uint(LOCAL_SIZE) + lid)] = 0u;
    for (uint k = 0u; k < uint(ITEMS); ++k) {
        uint i = base + k * uint(LOCAL_SIZE) + lid;
        if (i < n) counts[PAD(((keys[i] >> shift) & DIGIT_MASK) * uint(LOCAL_SIZE) + lid)] += 1u;
    }
    barrier();
    for (uint d = lid; d < uint(DIGITS); d += uint(LOCAL_SIZE)) {
        uint sum = 0u;
        for (uint t = 0u; t < uint(LOCAL_SIZE); ++t) sum += counts[PAD(d * uint(LOCAL_SIZE) + t)];
        hist[d * blocks + b] = sum;
    }
}

#elif defined(KERNEL_RADIX_SCATTER)
layout(std430, binding = 1) readonly buffer KeysIn { uint keys_in[]; };
layout(std430, binding = 2) readonly buffer ValuesIn { uint values_in[]; };
layout(std430, binding = 3) writeonly buffer KeysOut { uint keys_out[]; };
layout(std430, binding = 4) writeonly buffer ValuesOut { uint values_out[]; };
layout(std430, binding = 5) readonly buffer Offsets { uint offsets[]; };
#define COUNT_WORDS (DIGITS * LOCAL_SIZE + DIGITS * LOCAL_SIZE / 32)
shared uint tk[TILE_WORDS];
shared uint tv[TILE_WORDS];
shared uint counts[COUNT_WORDS];
shared uint start[DIGITS];
// The block sorted by digit in shared memory by one counting sort over the (digit, invocation)
// count matrix, then scattered (sort.cl's radix_scatter).
void main() {
    uint b = flat_group();
    if (b >= group_count) return;
    uint lid = gl_LocalInvocationID.x, base = b * uint(BLOCK);
    for (uint k = 0u; k < uint(ITEMS); ++k) {
        uint i = k * uint(LOCAL_SIZE) + lid;
        bool valid = base + i < n;
        tk[PAD(i)] = valid ? keys_in[base + i] : 0xFFFFFFFFu;
        tv[PAD(i)] = valid ? values_in[base + i] : 0u;
    }
    for (uint d = 0u; d < uint(DIGITS); ++d) counts[PAD(d * uint(LOCAL_SIZE) + lid)] = 0u;
    barrier();
    uint key[ITEMS];
    uint value[ITEMS];
    for (uint k = 0u; k < uint(ITEMS); ++k) {
        key[k] = tk[PAD(lid * uint(ITEMS) + k)];
        value[k] = tv[PAD(lid * uint(ITEMS) + k)];
        counts[PAD(((key[k] >> shift) & DIGIT_MASK) * uint(LOCAL_SIZE) + lid)] += 1u;
    }
    barrier();
    uint run = 0u;
    for (uint j = 0u; j < uint(DIGITS); ++j) {
        uint at = PAD(lid * uint(DIGITS) + j);
        uint v = counts[at];
        counts[at] = run;
        run += v;
    }
    uint prefix = group_exclusive(run, lid);
    for (uint j = 0u; j < uint(DIGITS); ++j) counts[PAD(lid * uint(DIGITS) + j)] += prefix;
    barrier();
    for (uint d = lid; d < uint(DIGITS); d += uint(LOCAL_SIZE)) start[d] = counts[PAD(d * uint(LOCAL_SIZE))];
    barrier();
    for (uint k = 0u; k < uint(ITEMS); ++k) {
        uint at = PAD(((key[k] >> shift) & DIGIT_MASK) * uint(LOCAL_SIZE) + lid);
        uint dst = counts[at];
        counts[at] = dst + 1u;
        tk[PAD(dst)] = key[k];
        tv[PAD(dst)] = value[k];
    }
    barrier();
    uint valid = min(uint(BLOCK), n - base);
    for (uint k = 0u; k < uint(ITEMS); ++k) {
        uint i = k * uint(LOCAL_SIZE) + lid;
        if (i < valid) {
            uint key_i = tk[PAD(i)], d = (key_i >> shift) & DIGIT_MASK;
            uint dst = offsets[d * blocks + b] + i - start[d];
            keys_out[dst] = key_i;
            values_out[dst] = tv[PAD(i)];
        }
    }
}

#elif defined(KERNEL_CELL_BOUNDS)
layout(std430, binding = 1) readonly buffer Keys { uint keys[]; };
layout(std430, binding = 2) writeonly buffer First { uint first[]; };
layout(std430, binding = 3) writeonly buffer Last { uint last[]; };
// The first and one-past-last position of every non-empty cell (sort.cl's cell_bounds).
void main() {
    if (flat_group() >= group_count) return;
    uint p = flat_id();
    if (p > n) return;
    uint before = keys[max(p, 1u) - 1u], here = keys[min(p, n - 1u)];
    if (p > 0u && p < n && before == here) return;
    if (p > 0u) last[before] = p;
    if (p < n) first[here] = p;
}

#elif defined(KERNEL_CELL_COUNTS)
layout(std430, binding = 2) readonly buffer First { uint first[]; };
layout(std430, binding = 3) readonly buffer Last { uint last[]; };
layout(std430, binding = 4) writeonly buffer Counts { uint counts[]; };
void main() {
    if (flat_group() >= group_count) return;
    uint c = flat_id();
    if (c <= cell_count) counts[c] = c < cell_count ? last[c] - first[c] : 0u;
}
#endif
