// Binning particles into a uniform grid (sort by cell): counting sort and LSD radix sort.
// Injected: LOCAL_SIZE (a power of two), ITEMS, BLOCK_ELEMENTS (LOCAL_SIZE x ITEMS: a radix
// block and a scan block), RADIX_BITS, DIGITS (1 << RADIX_BITS), SMALL_CELL (the counting
// fix-up's per-work-item limit). The grid (cells per side, origin, inverse cell size) is a
// kernel argument: one build serves every grid.
//
// Kernels (host drivers: gpgpu/workloads/sort/opencl.py):
//   cell_histogram     counting (1): cell id per particle, rank = atomic_inc(&count[cell])
//   scan_blocks        exclusive scan of each block, its total to sums[block]     (any scan, pass 1)
//   add_offsets        adds offsets[block] to each element of its block            (any scan, pass 3)
//   counting_scatter   counting (3): order[cell_start[cell] + rank] = particle
//   sort_small_cells   counting (4): a cell of <= SMALL_CELL sorted by its work-item; longer
//                      ones appended to a list
//   sort_big_cells     counting (4): each work-group bitonic-sorts listed cells in global memory
//   cell_keys          radix (0): key = cell id, value = particle index
//   radix_histogram    radix, per pass: per-block digit counts to hist[digit * blocks + block]
//   radix_scatter      radix, per pass: block-local stable counting sort by digit, scatter
//   cell_bounds        radix (end): first and one-past-last position of each non-empty cell
//   cell_counts        radix (end): counts = last - first (then scanned into cell_start)
//
// The exclusive scan (scan_blocks / add_offsets, group_exclusive) is the Blelloch
// three-phase scan of kernels/scan/scan.cl for uint, ported: the kernel tree has no shared
// include yet (see the sort workload's report).

#define BLOCK BLOCK_ELEMENTS
#define PAD(i) ((i) + ((i) >> 5))  // one local word skipped every 32: no bank-aligned stride
#define TILE_WORDS PAD(BLOCK)
#define DIGIT_MASK ((uint)(DIGITS - 1))

// ---- the grid ---------------------------------------------------------------------------------
// floor((p - origin) * inv_cell) per axis, clamped to the grid: one subtraction and one
// multiplication, each correctly rounded (no division, nothing to contract into an FMA), so the
// cell ids equal NumPy's float32 ones bit for bit.
inline uint axis_cell(float p, float origin, float inv_cell, uint grid) {
    float v = floor((p - origin) * inv_cell);
    v = fmin(fmax(v, 0.0f), (float)(grid - 1));
    return (uint)v;
}

inline uint cell_of(float4 p, float origin, float inv_cell, uint grid) {
    uint gx = axis_cell(p.x, origin, inv_cell, grid), gy = axis_cell(p.y, origin, inv_cell, grid);
    uint gz = axis_cell(p.z, origin, inv_cell, grid);
    return (gz * grid + gy) * grid + gx;
}

// ---- the group's exclusive scan of LOCAL_SIZE values (scan.cl's Blelloch tree) -----------------
inline uint group_exclusive(uint value, __local uint* s, __local uint* total, uint lid) {
    s[lid] = value;
    barrier(CLK_LOCAL_MEM_FENCE);
    for (uint d = 1; d < LOCAL_SIZE; d <<= 1) {  // up-sweep
        uint i = (lid + 1) * 2 * d - 1;
        if (i < LOCAL_SIZE) s[i] += s[i - d];
        barrier(CLK_LOCAL_MEM_FENCE);
    }
    if (lid == 0) {
        *total = s[LOCAL_SIZE - 1];
        s[LOCAL_SIZE - 1] = 0u;
    }
    barrier(CLK_LOCAL_MEM_FENCE);
    for (uint d = LOCAL_SIZE >> 1; d >= 1; d >>= 1) {  // down-sweep
        uint i = (lid + 1) * 2 * d - 1;
        if (i < LOCAL_SIZE) {
            uint left = s[i - d];
            s[i - d] = s[i];
            s[i] += left;
        }
        barrier(CLK_LOCAL_MEM_FENCE);
    }
    uint mine = s[lid];
    barrier(CLK_LOCAL_MEM_FENCE);
    return mine;
}

// ---- multi-level exclusive scan: pass 1 and pass 3 (scan.cl's scan_blocks / add_offsets) -------
__kernel __attribute__((reqd_work_group_size(LOCAL_SIZE, 1, 1)))
void scan_blocks(const __global uint* x, __global uint* out, __global uint* sums, const uint n) {
    __local uint tile[TILE_WORDS];
    __local uint s[LOCAL_SIZE];
    __local uint total;
    uint lid = get_local_id(0), base = get_group_id(0) * BLOCK;
    for (uint k = 0; k < ITEMS; ++k) {  // coalesced loads
        uint i = k * LOCAL_SIZE + lid;
        tile[PAD(i)] = base + i < n ? x[base + i] : 0u;
    }
    barrier(CLK_LOCAL_MEM_FENCE);
    uint run = 0u;
    for (uint k = 0; k < ITEMS; ++k) {  // each work-item's ITEMS consecutive values, in place
        uint i = lid * ITEMS + k;
        uint v = tile[PAD(i)];
        tile[PAD(i)] = run;
        run += v;
    }
    uint prefix = group_exclusive(run, s, &total, lid);
    for (uint k = 0; k < ITEMS; ++k) tile[PAD(lid * ITEMS + k)] += prefix;
    barrier(CLK_LOCAL_MEM_FENCE);
    for (uint k = 0; k < ITEMS; ++k) {
        uint i = k * LOCAL_SIZE + lid;
        if (base + i < n) out[base + i] = tile[PAD(i)];
    }
    if (lid == 0) sums[get_group_id(0)] = total;
}

__kernel void add_offsets(__global uint* out, const __global uint* offsets, const uint n) {
    uint i = get_global_id(0);
    if (i < n) out[i] += offsets[i / BLOCK];
}

// ---- counting sort ----------------------------------------------------------------------------
__kernel void cell_histogram(const __global float4* pos, __global uint* cells, __global uint* rank,
                             volatile __global uint* count, const uint n, const float origin,
                             const float inv_cell, const uint grid) {
    uint i = get_global_id(0);
    if (i >= n) return;
    uint c = cell_of(pos[i], origin, inv_cell, grid);
    cells[i] = c;
    rank[i] = atomic_inc(&count[c]);  // the old count: this particle's slot in its cell
}

__kernel void counting_scatter(const __global uint* cells, const __global uint* rank,
                               const __global uint* cell_start, __global uint* order, const uint n) {
    uint i = get_global_id(0);
    if (i >= n) return;
    order[cell_start[cells[i]] + rank[i]] = i;
}

// A cell's segment in atomic order -> ascending particle index (the stable order).
__kernel void sort_small_cells(const __global uint* cell_start, __global uint* order,
                               __global uint* big_list, volatile __global uint* big_count, const uint cells) {
    uint c = get_global_id(0);
    if (c >= cells) return;
    uint s = cell_start[c], k = cell_start[c + 1] - s;
    if (k > SMALL_CELL) {
        big_list[atomic_inc(big_count)] = c;  // list order is free: each cell is sorted on its own
        return;
    }
    __global uint* seg = order + s;
    for (uint j = 1; j < k; ++j) {  // insertion sort
        uint v = seg[j];
        uint m = j;
        while (m > 0) {  // no load at m - 1 once m is 0, even where lanes run in lockstep
            uint u = seg[m - 1];
            if (u <= v) break;
            seg[m] = u;
            --m;
        }
        seg[m] = v;
    }
}

inline void compare_swap(__global uint* seg, uint i, uint j) {
    uint a = seg[i], b = seg[j];
    if (a > b) {
        seg[i] = b;
        seg[j] = a;
    }
}

// The listed long cells, each sorted by one work-group: the all-ascending bitonic network over
// P = next power of two >= k, positions past k being +infinity (a comparator that reaches past
// the end leaves the lower element where it is, so it is skipped).
__kernel __attribute__((reqd_work_group_size(LOCAL_SIZE, 1, 1)))
void sort_big_cells(const __global uint* cell_start, __global uint* order, const __global uint* big_list,
                    const __global uint* big_count) {
    uint lid = get_local_id(0), listed = big_count[0];
    for (uint j = get_group_id(0); j < listed; j += get_num_groups(0)) {
        uint c = big_list[j];
        uint s = cell_start[c], k = cell_start[c + 1] - s;
        uint p = 1;
        while (p < k) p <<= 1;
        __global uint* seg = order + s;
        for (uint size = 2; size <= p; size <<= 1) {
            uint half_size = size >> 1;
            for (uint t = lid; t < p / 2; t += LOCAL_SIZE) {  // the flip: i against its mirror in the block
                uint blk = t / half_size, off = t % half_size;
                uint i = blk * size + off, m = blk * size + size - 1 - off;
                if (m < k) compare_swap(seg, i, m);
            }
            barrier(CLK_GLOBAL_MEM_FENCE);
            for (uint stride = size >> 2; stride > 0; stride >>= 1) {
                for (uint t = lid; t < p / 2; t += LOCAL_SIZE) {
                    uint i = (t / stride) * 2 * stride + t % stride;
                    if (i + stride < k) compare_swap(seg, i, i + stride);
                }
                barrier(CLK_GLOBAL_MEM_FENCE);
            }
        }
    }
}

// ---- radix sort -------------------------------------------------------------------------------
__kernel void cell_keys(const __global float4* pos, __global uint* keys, __global uint* values, const uint n,
                        const float origin, const float inv_cell, const uint grid) {
    uint i = get_global_id(0);
    if (i >= n) return;
    keys[i] = cell_of(pos[i], origin, inv_cell, grid);
    values[i] = i;
}

// Digit counts of each block, digit-major: the scan of hist is then each (digit, block)'s
// first output position. No atomics: each work-item counts into its own column of a
// digits x local_size matrix (a crowded digit contends for nothing), whose rows are then summed.
#define COUNT_WORDS PAD(DIGITS * LOCAL_SIZE)
__kernel __attribute__((reqd_work_group_size(LOCAL_SIZE, 1, 1)))
void radix_histogram(const __global uint* keys, __global uint* hist, const uint n, const uint shift,
                     const uint blocks) {
    __local uint counts[COUNT_WORDS];
    uint lid = get_local_id(0), b = get_group_id(0), base = b * BLOCK;
    for (uint d = 0; d < DIGITS; ++d) counts[PAD(d * LOCAL_SIZE + lid)] = 0u;
    for (uint k = 0; k < ITEMS; ++k) {  // coalesced: only the counts matter here, not the order
        uint i = base + k * LOCAL_SIZE + lid;
        if (i < n) counts[PAD(((keys[i] >> shift) & DIGIT_MASK) * LOCAL_SIZE + lid)] += 1u;
    }
    barrier(CLK_LOCAL_MEM_FENCE);
    for (uint d = lid; d < DIGITS; d += LOCAL_SIZE) {
        uint sum = 0u;
        for (uint t = 0; t < LOCAL_SIZE; ++t) sum += counts[PAD(d * LOCAL_SIZE + t)];
        hist[d * blocks + b] = sum;
    }
}

// The block sorted by digit in local memory, stably, by one counting sort: each work-item counts
// the digits of its ITEMS consecutive keys into its column of counts[digit][work-item]; the
// exclusive scan of that matrix, digit-major, is where each work-item's first key of each digit
// goes (digits in order, work-items in order within a digit, keys in order within a work-item:
// stable); each key is placed there, then written to offsets[digit * blocks + block] + (its
// position - its digit's first position in the block). Keys past n are 0xFFFFFFFF: their digit is
// the largest and they are the block's last keys, so they end the block and are not written.
__kernel __attribute__((reqd_work_group_size(LOCAL_SIZE, 1, 1)))
void radix_scatter(const __global uint* keys_in, const __global uint* values_in, __global uint* keys_out,
                   __global uint* values_out, const __global uint* offsets, const uint n, const uint shift,
                   const uint blocks) {
    __local uint tk[TILE_WORDS];
    __local uint tv[TILE_WORDS];
    __local uint counts[COUNT_WORDS];
    __local uint s[LOCAL_SIZE];
    __local uint total;
    __local uint start[DIGITS];
    uint lid = get_local_id(0), b = get_group_id(0), base = b * BLOCK;
    for (uint k = 0; k < ITEMS; ++k) {  // coalesced loads
        uint i = k * LOCAL_SIZE + lid;
        bool valid = base + i < n;
        tk[PAD(i)] = valid ? keys_in[base + i] : 0xFFFFFFFFu;
        tv[PAD(i)] = valid ? values_in[base + i] : 0u;
    }
    for (uint d = 0; d < DIGITS; ++d) counts[PAD(d * LOCAL_SIZE + lid)] = 0u;
    barrier(CLK_LOCAL_MEM_FENCE);
    uint key[ITEMS], value[ITEMS];
    for (uint k = 0; k < ITEMS; ++k) {  // this work-item's consecutive keys, counted in its column
        key[k] = tk[PAD(lid * ITEMS + k)];
        value[k] = tv[PAD(lid * ITEMS + k)];
        counts[PAD(((key[k] >> shift) & DIGIT_MASK) * LOCAL_SIZE + lid)] += 1u;
    }
    barrier(CLK_LOCAL_MEM_FENCE);
    uint run = 0u;  // the matrix's exclusive scan: DIGITS consecutive entries per work-item, then the group's
    for (uint j = 0; j < DIGITS; ++j) {
        uint at = PAD(lid * DIGITS + j);
        uint v = counts[at];
        counts[at] = run;
        run += v;
    }
    uint prefix = group_exclusive(run, s, &total, lid);
    for (uint j = 0; j < DIGITS; ++j) counts[PAD(lid * DIGITS + j)] += prefix;
    barrier(CLK_LOCAL_MEM_FENCE);
    for (uint d = lid; d < DIGITS; d += LOCAL_SIZE) start[d] = counts[PAD(d * LOCAL_SIZE)];
    barrier(CLK_LOCAL_MEM_FENCE);  // before work-item 0 moves its cursors on
    for (uint k = 0; k < ITEMS; ++k) {  // every read of tk is done: place the keys in digit order
        uint at = PAD(((key[k] >> shift) & DIGIT_MASK) * LOCAL_SIZE + lid);
        uint dst = counts[at];
        counts[at] = dst + 1u;
        tk[PAD(dst)] = key[k];
        tv[PAD(dst)] = value[k];
    }
    barrier(CLK_LOCAL_MEM_FENCE);
    uint valid = min((uint)BLOCK, n - base);
    for (uint k = 0; k < ITEMS; ++k) {  // coalesced where a digit's keys are
        uint i = k * LOCAL_SIZE + lid;
        if (i < valid) {
            uint key_i = tk[PAD(i)], d = (key_i >> shift) & DIGIT_MASK;
            uint dst = offsets[d * blocks + b] + i - start[d];
            keys_out[dst] = key_i;
            values_out[dst] = tv[PAD(i)];
        }
    }
}

// cell_start from the sorted keys, in O(n + cells) with no search and no long loop: the first and
// one-past-last position of every non-empty cell (at the boundaries of the sorted keys; each
// entry written by one work-item, both arrays cleared to 0 first, so an empty cell has 0 and 0),
// then counts = last - first, whose exclusive scan is cell_start (an empty cell starts where the
// next non-empty one does).
__kernel void cell_bounds(const __global uint* keys, __global uint* first, __global uint* last, const uint n) {
    uint p = get_global_id(0);
    if (p > n) return;
    uint before = keys[max(p, 1u) - 1u], here = keys[min(p, n - 1u)];  // in bounds at p = 0 and p = n
    if (p > 0 && p < n && before == here) return;
    if (p > 0) last[before] = p;
    if (p < n) first[here] = p;
}

__kernel void cell_counts(const __global uint* first, const __global uint* last, __global uint* counts,
                          const uint cells) {
    uint c = get_global_id(0);
    if (c <= cells) counts[c] = c < cells ? last[c] - first[c] : 0u;
}
