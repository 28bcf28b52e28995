// The uniform grid's build, shared by the particle workloads (particles, sph): the GLSL twin of
// kernels/shared/uniform_grid.cl (a stable counting sort of particle indices by linear cell id).
// Included textually after #version (gpgpu/backends/kernelsrc.py); the including file provides,
// before the include: the entry define (KERNEL_GRID_COUNT, KERNEL_SCAN_BLOCKS, KERNEL_ADD_OFFSETS,
// KERNEL_SCATTER or KERNEL_RANK), the work-group size (SCAN_LOCAL for the two scan entries), the
// uniforms `group_count` (work-groups, folded 2-D by the host) and `n` (the scan's values at this
// level), flat_group() and flat_id(), and the macros
//   GRID_POS_T     the element type of its position buffer (binding 0)
//   GRID_N         the particle count
//   GRID_CELL(i)   the linear cell id (uint) of particle i, reading pos[]
//   SCAN_LOCAL, SCAN_ITEMS   the scan block is SCAN_LOCAL x SCAN_ITEMS values
// Bindings: grid_count 0 pos, 5 counters, 6 cell of particle, 7 slot of particle;
//           scatter 4 unsorted, 5 cell_start, 6 cell of particle, 7 slot of particle;
//           rank 4 unsorted, 5 cell_start, 6 cell of particle, 7 order;
//           scan 0 input, 1 output, 2 block sums; add_offsets 1 output, 2 offsets.
#ifndef SCAN_BLOCK
#define SCAN_BLOCK (SCAN_LOCAL * SCAN_ITEMS)
#endif

#if defined(KERNEL_GRID_COUNT)
layout(std430, binding = 0) readonly buffer Pos { GRID_POS_T pos[]; };
layout(std430, binding = 5) buffer CellCount { uint cell_count[]; };
layout(std430, binding = 6) writeonly buffer CellOf { uint cell_of_p[]; };
layout(std430, binding = 7) writeonly buffer SlotOf { uint slot_of_p[]; };

void main() {
    if (flat_group() >= group_count) return;
    uint i = flat_id();
    if (i >= GRID_N) return;
    uint id = GRID_CELL(i);
    cell_of_p[i] = id;
    slot_of_p[i] = atomicAdd(cell_count[id], 1u);
}

#elif defined(KERNEL_SCATTER)
layout(std430, binding = 4) writeonly buffer Unsorted { uint unsorted[]; };
layout(std430, binding = 5) readonly buffer CellStart { uint cell_start[]; };
layout(std430, binding = 6) readonly buffer CellOf { uint cell_of_p[]; };
layout(std430, binding = 7) readonly buffer SlotOf { uint slot_of_p[]; };

void main() {
    if (flat_group() >= group_count) return;
    uint i = flat_id();
    if (i >= GRID_N) return;
    unsorted[cell_start[cell_of_p[i]] + slot_of_p[i]] = i;
}

#elif defined(KERNEL_RANK)
layout(std430, binding = 4) readonly buffer Unsorted { uint unsorted[]; };
layout(std430, binding = 5) readonly buffer CellStart { uint cell_start[]; };
layout(std430, binding = 6) readonly buffer CellOf { uint cell_of_p[]; };
layout(std430, binding = 7) writeonly buffer Order { uint order[]; };

void main() {
    if (flat_group() >= group_count) return;
    uint i = flat_id();
    if (i >= GRID_N) return;
    uint id = cell_of_p[i], b = cell_start[id], e = cell_start[id + 1u], rank = 0u;
    for (uint t = b; t < e; ++t) rank += unsorted[t] < i ? 1u : 0u;
    order[b + rank] = i;
}

// The counting sort's exclusive scan: kernels/scan/scan.comp's Blelloch tree for uint data.
#elif defined(KERNEL_SCAN_BLOCKS)
#define SCAN_PAD(i) ((i) + ((i) >> 5))
layout(std430, binding = 0) readonly buffer In { uint x[]; };
layout(std430, binding = 1) writeonly buffer Out { uint out_data[]; };
layout(std430, binding = 2) writeonly buffer Sums { uint sums[]; };
shared uint tile[SCAN_BLOCK + SCAN_BLOCK / 32];
shared uint s[SCAN_LOCAL];
shared uint total;

uint group_exclusive(uint value, uint lid) {
    s[lid] = value;
    barrier();
    for (uint d = 1u; d < uint(SCAN_LOCAL); d <<= 1) {  // up-sweep
        uint i = (lid + 1u) * 2u * d - 1u;
        if (i < uint(SCAN_LOCAL)) s[i] += s[i - d];
        barrier();
    }
    if (lid == 0u) {
        total = s[SCAN_LOCAL - 1];
        s[SCAN_LOCAL - 1] = 0u;
    }
    barrier();
    for (uint d = uint(SCAN_LOCAL) >> 1; d >= 1u; d >>= 1) {  // down-sweep
        uint i = (lid + 1u) * 2u * d - 1u;
        if (i < uint(SCAN_LOCAL)) {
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

void main() {
    uint group = flat_group();
    if (group >= group_count) return;
    uint lid = gl_LocalInvocationID.x, base = group * uint(SCAN_BLOCK);
    for (uint k = 0u; k < uint(SCAN_ITEMS); ++k) {
        uint i = k * uint(SCAN_LOCAL) + lid;
        tile[SCAN_PAD(i)] = base + i < n ? x[base + i] : 0u;
    }
    barrier();
    uint run = 0u;
    for (uint k = 0u; k < uint(SCAN_ITEMS); ++k) {
        uint i = lid * uint(SCAN_ITEMS) + k;
        uint v = tile[SCAN_PAD(i)];
        tile[SCAN_PAD(i)] = run;
        run += v;
    }
    uint prefix = group_exclusive(run, lid);
    for (uint k = 0u; k < uint(SCAN_ITEMS); ++k) tile[SCAN_PAD(lid * uint(SCAN_ITEMS) + k)] += prefix;
    barrier();
    for (uint k = 0u; k < uint(SCAN_ITEMS); ++k) {
        uint i = k * uint(SCAN_LOCAL) + lid;
        if (base + i < n) out_data[base + i] = tile[SCAN_PAD(i)];
    }
    if (lid == 0u) sums[group] = total;
}

#elif defined(KERNEL_ADD_OFFSETS)
layout(std430, binding = 1) buffer Out { uint out_data[]; };
layout(std430, binding = 2) readonly buffer Offsets { uint offsets[]; };

void main() {
    if (flat_group() >= group_count) return;
    uint i = flat_id();
    if (i < n) out_data[i] += offsets[i / uint(SCAN_BLOCK)];
}
#endif
