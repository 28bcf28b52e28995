#version 430
// Memory spaces compared: the GLSL twin of memspace.cl (the read patterns and their exact sums:
// gpgpu/workloads/memspace). Injected after #version: ITEMS, TILE, TABLE_SIZE and the entry's own
// LOCAL_SIZE, CONTIGUOUS, STRIDE, BANK_STRIDE, TABLE_CONSTANT, ARRAY_SIZE or GROUP_X / GROUP_Y, and
// one entry: KERNEL_COALESCED, KERNEL_STRIDED, KERNEL_RANDOM, KERNEL_LOCAL_BANKS, KERNEL_BROADCAST,
// KERNEL_DIVERGENT, KERNEL_PRIVATE, KERNEL_IMAGE_2D or KERNEL_BUFFER_2D.
// Uniforms: n (reads), rows (the strided walk's m; the 2-D image's rows), width (2-D) and
// group_count (the real number of work-groups, folded by the host into a 2-D dispatch).
// Bindings: storage 0 x / the image buffer, 1 perm, 2 sums, 3 the global table, 4 x as floats
// (the tail of vec4 loads); uniform block 0
// the constant table; texture unit 0 the image.

#ifndef TABLE_CONSTANT
#define TABLE_CONSTANT 0
#endif
#ifndef VECTOR_WIDTH
#define VECTOR_WIDTH 1
#endif

#if defined(KERNEL_IMAGE_2D) || defined(KERNEL_BUFFER_2D)
layout(local_size_x = GROUP_X, local_size_y = GROUP_Y) in;
#else
layout(local_size_x = LOCAL_SIZE) in;
#endif

uniform uint n;
uniform uint rows;
uniform uint width;
uniform uint group_count;

layout(std430, binding = 2) writeonly buffer Sums { float sums[]; };

// Work-groups beyond GL_MAX_COMPUTE_WORK_GROUP_COUNT.x arrive as rows of a 2-D grid.
uint flat_group() { return gl_WorkGroupID.y * gl_NumWorkGroups.x + gl_WorkGroupID.x; }

#define UNROLLED_4(READ) \
    int k = 0; \
    for (; k + 3 < ITEMS; k += 4) { READ(acc0, k) READ(acc1, k + 1) READ(acc2, k + 2) READ(acc3, k + 3) } \
    for (; k < ITEMS; ++k) { READ(acc0, k) }

#define ACCUMULATORS float acc0 = 0.0, acc1 = 0.0, acc2 = 0.0, acc3 = 0.0
#define SUM ((acc0 + acc1) + (acc2 + acc3))

#if defined(KERNEL_COALESCED) || defined(KERNEL_STRIDED) || defined(KERNEL_RANDOM)
#if defined(KERNEL_COALESCED) && VECTOR_WIDTH == 4
layout(std430, binding = 0) readonly buffer X { vec4 xv[]; };  // whole vec4s
layout(std430, binding = 4) readonly buffer XTail { float x[]; };  // the same buffer as floats
#define VTYPE vec4
#define HORIZONTAL(v) (((v).x + (v).y) + ((v).z + (v).w))
#else
layout(std430, binding = 0) readonly buffer X { float x[]; };
#define xv x
#define VTYPE float
#define HORIZONTAL(v) (v)
#endif
layout(std430, binding = 1) readonly buffer Perm { uint perm[]; };

// coalesced: position p reads the VECTOR_WIDTH elements from p * VECTOR_WIDTH (whole vectors;
// invocation 0 adds the last n % VECTOR_WIDTH elements)
#define COALESCED_READ(acc, k) { if (p < positions) acc += xv[p]; p += step; }
#define RANDOM_READ(acc, k) { if (p < n) acc += x[perm[p]]; p += step; }
// The same reads for a work-item whose last position is in range (all but the tail's): NVIDIA's GL
// compiler issues guarded loads one at a time (kernels/reduce/reduce.comp, WHOLE_CHUNK, has the
// measured effect), so the common case takes a loop with no bounds checks.
#define COALESCED_READ_WHOLE(acc, k) { acc += xv[p]; p += step; }
#define RANDOM_READ_WHOLE(acc, k) { acc += x[perm[p]]; p += step; }
#define LAST_POSITION (p + uint(ITEMS - 1) * step)
#define UNROLLED_4_IN_RANGE(READ, WHOLE_READ, limit) \
    if (LAST_POSITION < (limit)) { UNROLLED_4(WHOLE_READ) } else { UNROLLED_4(READ) }
// position p = q * rows + r reads element r * STRIDE + q; (q, r) advance with one carry
#define STRIDED_READ(acc, k) { \
    uint e = r * uint(STRIDE) + q; \
    if (q < uint(STRIDE) && e < n) acc += x[e]; \
    r += dr; q += dq; \
    if (r >= rows) { r -= rows; ++q; } }

void main() {
    uint group = flat_group();
    if (group >= group_count) return;  // the padding of the 2-D grid
    uint gid = group * uint(LOCAL_SIZE) + gl_LocalInvocationID.x;
#if CONTIGUOUS
    uint p = gid * uint(ITEMS), step = 1u;
#else
    uint p = gid, step = group_count * uint(LOCAL_SIZE);
#endif
#if defined(KERNEL_COALESCED)
    uint positions = n / uint(VECTOR_WIDTH);
    VTYPE acc0 = VTYPE(0.0), acc1 = VTYPE(0.0), acc2 = VTYPE(0.0), acc3 = VTYPE(0.0);
    UNROLLED_4_IN_RANGE(COALESCED_READ, COALESCED_READ_WHOLE, positions)
    float total = HORIZONTAL((acc0 + acc1) + (acc2 + acc3));
    if (gid == 0u) for (uint e = positions * uint(VECTOR_WIDTH); e < n; ++e) total += x[e];
    sums[gid] = total;
#else
    ACCUMULATORS;
#if defined(KERNEL_RANDOM)
    UNROLLED_4_IN_RANGE(RANDOM_READ, RANDOM_READ_WHOLE, n)
#else
    uint q = p / rows, r = p % rows, dq = step / rows, dr = step % rows;
    UNROLLED_4(STRIDED_READ)
#endif
    sums[gid] = SUM;
#endif
}

#elif defined(KERNEL_IMAGE_2D) || defined(KERNEL_BUFFER_2D)
#if defined(KERNEL_IMAGE_2D)
layout(binding = 0) uniform sampler2D image;
#define LOAD(column, row) texelFetch(image, ivec2(column, row), 0).r
#else
layout(std430, binding = 0) readonly buffer Image { float image[]; };
#define LOAD(column, row) image[(row) * width + (column)]
#endif
#define COLUMN_READ(acc, k) { uint row = first_row + uint(k); if (row < rows) acc += LOAD(column, row); }

// ITEMS texels down one column of the width x rows image.
void main() {
    uint column = gl_GlobalInvocationID.x, block = gl_GlobalInvocationID.y, first_row = block * uint(ITEMS);
    if (column >= width || first_row >= rows) return;
    ACCUMULATORS;
    UNROLLED_4(COLUMN_READ)
    sums[block * width + column] = SUM;
}

#else
// ---- on-chip spaces: a small table read n times in all, ITEMS reads per work-item ------------
// Read indices are masked into bounds, so no load needs a guard: past the work-item's count a
// read adds 0 (a select, no branch around the load).
#define TABLE_READ(acc, k, value) acc += (uint(k) < count) ? (value) : 0.0;

#if TABLE_CONSTANT
layout(std140, binding = 0) uniform Table { vec4 table4[TABLE_SIZE / 4]; };  // std140: 16-byte elements
#define TABLE(i) table4[(i) >> 2][(i) & 3u]
#else
layout(std430, binding = 3) readonly buffer Table { float table[]; };
#define TABLE(i) table[i]
#endif

#if defined(KERNEL_LOCAL_BANKS)
shared float tile[TILE];
// neighbouring invocations BANK_STRIDE words apart (a 32-way conflict at 32 on 32 banks)
#define BANK_READ(acc, k) TABLE_READ(acc, k, tile[(bank + uint(k)) & uint(TILE - 1)])
#elif defined(KERNEL_BROADCAST)
#define BROADCAST_READ(acc, k) TABLE_READ(acc, k, TABLE(uint(k) & uint(TABLE_SIZE - 1)))
#elif defined(KERNEL_DIVERGENT)
#define DIVERGENT_READ(acc, k) TABLE_READ(acc, k, TABLE((gid + uint(k)) & uint(TABLE_SIZE - 1)))
#elif defined(KERNEL_PRIVATE)
#define PRIVATE_READ(acc, k) { TABLE_READ(acc, k, arr[i]) i = (i + 1u == uint(ARRAY_SIZE)) ? 0u : i + 1u; }
#endif

void main() {
    uint group = flat_group();
    if (group >= group_count) return;  // uniform per work-group: no barrier is skipped by half a group
    uint lid = gl_LocalInvocationID.x, gid = group * uint(LOCAL_SIZE) + lid;
    uint start = gid * uint(ITEMS);
    uint count = start >= n ? 0u : min(n - start, uint(ITEMS));
    ACCUMULATORS;
#if defined(KERNEL_LOCAL_BANKS)
    for (uint t = lid; t < uint(TILE); t += uint(LOCAL_SIZE)) tile[t] = TABLE(t);
    barrier();
    uint bank = lid * uint(BANK_STRIDE);
    UNROLLED_4(BANK_READ)
#elif defined(KERNEL_BROADCAST)
    UNROLLED_4(BROADCAST_READ)
#elif defined(KERNEL_DIVERGENT)
    UNROLLED_4(DIVERGENT_READ)
#elif defined(KERNEL_PRIVATE)
    float arr[ARRAY_SIZE];
    for (uint j = 0u; j < uint(ARRAY_SIZE); ++j) arr[j] = TABLE((gid + j) & uint(TABLE_SIZE - 1));
    uint i = gid % uint(ARRAY_SIZE);
    UNROLLED_4(PRIVATE_READ)
#endif
    sums[gid] = SUM;
}
#endif
