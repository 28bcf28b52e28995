// The uniform grid's build, shared by the particle workloads (particles, sph): a stable counting
// sort of particle indices by linear cell id. Included textually (gpgpu/backends/kernelsrc.py:
// `#include "shared/uniform_grid.cl"`); the including file defines, before the include:
//   GRID_PARAMS          the type of its parameter block (kernels take `__constant GRID_PARAMS*`)
//   GRID_POS_T           the element type of its position buffer
//   GRID_N(P)            the particle count, from the block P
//   GRID_CELL(P, pos, i) the linear cell id (uint, < cells) of particle i
//   SCAN_LOCAL           the scan's work-group (a power of two), SCAN_ITEMS values per work-item
// Kernels (host side: gpgpu/workloads/shared/uniform_grid_opencl.py):
//   grid_count           cell id and atomic slot per particle, cell counts
//   scan_blocks, add_offsets   exclusive scan of the counts (kernels/scan's Blelloch tree, uint)
//   grid_scatter         particle index to its cell's range, in slot order
//   grid_rank            stable order: rank within the cell = smaller indices there
// The order is stable whatever order the atomics took: the result is bit-deterministic.

#ifndef INLINE
#define INLINE static inline __attribute__((always_inline))
#endif

__kernel void grid_count(__constant GRID_PARAMS* prm, __global const GRID_POS_T* pos, volatile __global uint* count,
                         __global uint* cell_of_p, __global uint* slot_of_p) {
    uint i = get_global_id(0);
    if (i >= GRID_N(prm)) return;
    uint id = GRID_CELL(prm, pos, i);
    cell_of_p[i] = id;
    slot_of_p[i] = atomic_inc(&count[id]);
}

__kernel void grid_scatter(__constant GRID_PARAMS* prm, __global const uint* cell_of_p,
                           __global const uint* slot_of_p, __global const uint* cell_start,
                           __global uint* unsorted) {
    uint i = get_global_id(0);
    if (i >= GRID_N(prm)) return;
    unsorted[cell_start[cell_of_p[i]] + slot_of_p[i]] = i;
}

__kernel void grid_rank(__constant GRID_PARAMS* prm, __global const uint* cell_of_p, __global const uint* cell_start,
                        __global const uint* unsorted, __global uint* order) {
    uint i = get_global_id(0);
    if (i >= GRID_N(prm)) return;
    uint id = cell_of_p[i], b = cell_start[id], e = cell_start[id + 1], rank = 0;
    for (uint t = b; t < e; ++t) rank += unsorted[t] < i;
    order[b + rank] = i;
}

// The counting sort's exclusive scan: kernels/scan/scan.cl's Blelloch tree for uint data.
#define SCAN_BLOCK (SCAN_LOCAL * SCAN_ITEMS)
#define SCAN_PAD(i) ((i) + ((i) >> 5))  // one local word in 32 skipped: no bank-aligned stride

INLINE uint grid_group_exclusive(uint value, __local uint* s, __local uint* total, uint lid) {
    s[lid] = value;
    barrier(CLK_LOCAL_MEM_FENCE);
    for (uint d = 1; d < SCAN_LOCAL; d <<= 1) {  // up-sweep
        uint i = (lid + 1) * 2 * d - 1;
        if (i < SCAN_LOCAL) s[i] += s[i - d];
        barrier(CLK_LOCAL_MEM_FENCE);
    }
    if (lid == 0) {
        *total = s[SCAN_LOCAL - 1];
        s[SCAN_LOCAL - 1] = 0;
    }
    barrier(CLK_LOCAL_MEM_FENCE);
    for (uint d = SCAN_LOCAL >> 1; d >= 1; d >>= 1) {  // down-sweep
        uint i = (lid + 1) * 2 * d - 1;
        if (i < SCAN_LOCAL) {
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

__kernel __attribute__((reqd_work_group_size(SCAN_LOCAL, 1, 1)))
void scan_blocks(__global const uint* x, __global uint* out, __global uint* sums, const uint n) {
    __local uint tile[SCAN_PAD(SCAN_BLOCK)];
    __local uint s[SCAN_LOCAL];
    __local uint total;
    uint lid = get_local_id(0), block = get_group_id(0), base = block * SCAN_BLOCK;
    for (uint k = 0; k < SCAN_ITEMS; ++k) {
        uint i = k * SCAN_LOCAL + lid;
        tile[SCAN_PAD(i)] = base + i < n ? x[base + i] : 0u;
    }
    barrier(CLK_LOCAL_MEM_FENCE);
    uint run = 0;
    for (uint k = 0; k < SCAN_ITEMS; ++k) {
        uint i = lid * SCAN_ITEMS + k;
        uint v = tile[SCAN_PAD(i)];
        tile[SCAN_PAD(i)] = run;
        run += v;
    }
    uint prefix = grid_group_exclusive(run, s, &total, lid);
    for (uint k = 0; k < SCAN_ITEMS; ++k) tile[SCAN_PAD(lid * SCAN_ITEMS + k)] += prefix;
    barrier(CLK_LOCAL_MEM_FENCE);
    for (uint k = 0; k < SCAN_ITEMS; ++k) {
        uint i = k * SCAN_LOCAL + lid;
        if (base + i < n) out[base + i] = tile[SCAN_PAD(i)];
    }
    if (lid == 0) sums[block] = total;
}

__kernel void add_offsets(__global uint* out, __global const uint* offsets, const uint n) {
    uint i = get_global_id(0);
    if (i < n) out[i] += offsets[i / SCAN_BLOCK];
}
