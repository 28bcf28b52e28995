// Memory spaces compared (gpgpu/workloads/memspace: the read patterns and their exact sums).
// Injected (-D): ITEMS (reads per work-item), TILE, TABLE_SIZE (powers of two), and per kernel
// LOCAL_SIZE, CONTIGUOUS (0: positions gid + k G, 1: gid * ITEMS + k), STRIDE, BANK_STRIDE,
// TABLE_CONSTANT (1: the table in __constant, 0: in __global), ARRAY_SIZE, VECTOR_WIDTH (floats per
// load of global-coalesced: 1, 4, 8 or 16).
// Every kernel writes one sum per work-item; the inputs are small integers, so any order of
// additions gives the same exact sum. Four accumulators keep the adds from serialising the loads.

// One program holds every kernel; a build defines what its cell's kernel needs, the rest default.
#ifndef LOCAL_SIZE
#define LOCAL_SIZE 1
#endif
#ifndef CONTIGUOUS
#define CONTIGUOUS 0
#endif
#ifndef STRIDE
#define STRIDE 1
#endif
#ifndef BANK_STRIDE
#define BANK_STRIDE 1
#endif
#ifndef TABLE_CONSTANT
#define TABLE_CONSTANT 0
#endif
#ifndef ARRAY_SIZE
#define ARRAY_SIZE 1
#endif
#ifndef VECTOR_WIDTH
#define VECTOR_WIDTH 1
#endif
#ifndef GROUP_X
#define GROUP_X 1
#define GROUP_Y 1
#endif

// The first position of a work-item and the step between its positions.
#if CONTIGUOUS
#define FIRST_POSITION(gid) ((gid) * ITEMS)
#define POSITION_STEP 1u
#else
#define FIRST_POSITION(gid) (gid)
#define POSITION_STEP ((uint)get_global_size(0))
#endif

#define UNROLLED_4(READ) \
    int k = 0; \
    for (; k + 3 < ITEMS; k += 4) { READ(acc0, k) READ(acc1, k + 1) READ(acc2, k + 2) READ(acc3, k + 3) } \
    for (; k < ITEMS; ++k) { READ(acc0, k) }

#define SUM_OUT(out, gid) out[gid] = (acc0 + acc1) + (acc2 + acc3)

// ---- global memory: the walks over n elements -------------------------------------------
// global-coalesced: position p reads the VECTOR_WIDTH elements p * VECTOR_WIDTH ..; the last
// n % VECTOR_WIDTH elements (no whole vector) are work-item 0's. Four positions a step, unguarded
// where all four are in range (the ceiling's loop: wide loads the CPU streams at its peak).
#if VECTOR_WIDTH == 1
#define VTYPE float
#define HORIZONTAL(v) (v)
#else
#define VTYPE_(w) float##w
#define VTYPE_W(w) VTYPE_(w)
#define VTYPE VTYPE_W(VECTOR_WIDTH)
#endif
#if VECTOR_WIDTH == 4
#define HORIZONTAL(v) (((v).x + (v).y) + ((v).z + (v).w))
#elif VECTOR_WIDTH == 8
#define HORIZONTAL(v) horizontal8(v)
#elif VECTOR_WIDTH == 16
#define HORIZONTAL(v) horizontal8((v).lo + (v).hi)
#endif
inline float horizontal8(float8 v) { const float4 h = v.lo + v.hi; return (h.x + h.y) + (h.z + h.w); }

__kernel __attribute__((reqd_work_group_size(LOCAL_SIZE, 1, 1)))
void read_coalesced(const __global VTYPE* xv, const __global float* x, __global float* sums, const uint n) {
    const uint gid = get_global_id(0), step = POSITION_STEP, positions = n / VECTOR_WIDTH;
    uint p = FIRST_POSITION(gid);
    VTYPE acc0 = 0.0f, acc1 = 0.0f, acc2 = 0.0f, acc3 = 0.0f;
    int k = 0;
    for (; k + 3 < ITEMS; k += 4, p += 4 * step) {
        if (p + 3 * step < positions) {
            acc0 += xv[p]; acc1 += xv[p + step]; acc2 += xv[p + 2 * step]; acc3 += xv[p + 3 * step];
        } else {
            if (p < positions) acc0 += xv[p];
            if (p + step < positions) acc1 += xv[p + step];
            if (p + 2 * step < positions) acc2 += xv[p + 2 * step];
        }
    }
    for (; k < ITEMS; ++k, p += step) if (p < positions) acc0 += xv[p];
    float total = HORIZONTAL((acc0 + acc1) + (acc2 + acc3));
    if (gid == 0) for (uint e = positions * VECTOR_WIDTH; e < n; ++e) total += x[e];
    sums[gid] = total;
}

// global-strided: position p = q * rows + r reads element r * STRIDE + q. (q, r) advance by the
// step's quotient and remainder with one carry: no division inside the loop.
#define STRIDED_READ(acc, k) { \
    const uint e = r * STRIDE + q; \
    if (q < STRIDE && e < n) acc += x[e]; \
    r += dr; q += dq; \
    if (r >= rows) { r -= rows; ++q; } }

__kernel __attribute__((reqd_work_group_size(LOCAL_SIZE, 1, 1)))
void read_strided(const __global float* x, __global float* sums, const uint n, const uint rows) {
    const uint gid = get_global_id(0), step = POSITION_STEP;
    const uint p0 = FIRST_POSITION(gid);
    uint q = p0 / rows, r = p0 % rows;
    const uint dq = step / rows, dr = step % rows;
    float acc0 = 0.0f, acc1 = 0.0f, acc2 = 0.0f, acc3 = 0.0f;
    UNROLLED_4(STRIDED_READ)
    SUM_OUT(sums, gid);
}

// global-random: position p reads element perm[p] (the index stream is walked like the data).
#define RANDOM_READ(acc, k) { if (p < n) acc += x[perm[p]]; p += step; }

__kernel __attribute__((reqd_work_group_size(LOCAL_SIZE, 1, 1)))
void read_random(const __global float* x, const __global uint* perm, __global float* sums, const uint n) {
    const uint gid = get_global_id(0), step = POSITION_STEP;
    uint p = FIRST_POSITION(gid);
    float acc0 = 0.0f, acc1 = 0.0f, acc2 = 0.0f, acc3 = 0.0f;
    UNROLLED_4(RANDOM_READ)
    SUM_OUT(sums, gid);
}

// ---- on-chip spaces: a small table read n times in all, ITEMS reads per work-item --------------
// Every read index stays in bounds (masked), so the loads need no guard: past the work-item's
// count a read adds 0 instead (one select, no branch around a load).
inline uint read_count(uint gid, uint n) {
    const uint start = gid * ITEMS;
    return start >= n ? 0u : min(n - start, (uint)ITEMS);
}

#define TABLE_READ(acc, k, value) acc += ((uint)(k) < count) ? (value) : 0.0f;

// local-banks: the work-group stages the tile, then reads it at (lid * BANK_STRIDE + k) mod TILE:
// neighbouring work-items BANK_STRIDE words apart (a 32-way conflict at 32 on 32 banks).
#define BANK_READ(acc, k) TABLE_READ(acc, k, tile[(bank + (k)) & (TILE - 1)])

__kernel __attribute__((reqd_work_group_size(LOCAL_SIZE, 1, 1)))
void read_local_banks(const __global float* table, __global float* sums, const uint n) {
    __local float tile[TILE];
    const uint lid = get_local_id(0), gid = get_global_id(0);
    for (uint t = lid; t < TILE; t += LOCAL_SIZE) tile[t] = table[t];
    barrier(CLK_LOCAL_MEM_FENCE);
    const uint count = read_count(gid, n), bank = lid * BANK_STRIDE;
    float acc0 = 0.0f, acc1 = 0.0f, acc2 = 0.0f, acc3 = 0.0f;
    UNROLLED_4(BANK_READ)
    SUM_OUT(sums, gid);
}

#if TABLE_CONSTANT
#define TABLE_SPACE __constant
#else
#define TABLE_SPACE const __global
#endif

// table-broadcast: read k of every work-item is table[k mod TABLE_SIZE], the same element for all.
#define BROADCAST_READ(acc, k) TABLE_READ(acc, k, table[(k) & (TABLE_SIZE - 1)])

__kernel __attribute__((reqd_work_group_size(LOCAL_SIZE, 1, 1)))
void read_broadcast(TABLE_SPACE float* table, __global float* sums, const uint n) {
    const uint gid = get_global_id(0), count = read_count(gid, n);
    float acc0 = 0.0f, acc1 = 0.0f, acc2 = 0.0f, acc3 = 0.0f;
    UNROLLED_4(BROADCAST_READ)
    SUM_OUT(sums, gid);
}

// table-divergent: read k of work-item gid is table[(gid + k) mod TABLE_SIZE]: all different.
#define DIVERGENT_READ(acc, k) TABLE_READ(acc, k, table[(gid + (k)) & (TABLE_SIZE - 1)])

__kernel __attribute__((reqd_work_group_size(LOCAL_SIZE, 1, 1)))
void read_divergent(TABLE_SPACE float* table, __global float* sums, const uint n) {
    const uint gid = get_global_id(0), count = read_count(gid, n);
    float acc0 = 0.0f, acc1 = 0.0f, acc2 = 0.0f, acc3 = 0.0f;
    UNROLLED_4(DIVERGENT_READ)
    SUM_OUT(sums, gid);
}

// private-array: arr[j] = table[(gid + j) mod TABLE_SIZE], then read at (gid + k) mod ARRAY_SIZE:
// an index no unrolling makes constant, so past some size the array lives in memory (spills).
#define PRIVATE_READ(acc, k) { TABLE_READ(acc, k, arr[i]) i = (i + 1 == ARRAY_SIZE) ? 0u : i + 1; }

__kernel __attribute__((reqd_work_group_size(LOCAL_SIZE, 1, 1)))
void read_private(const __global float* table, __global float* sums, const uint n) {
    const uint gid = get_global_id(0), count = read_count(gid, n);
    float arr[ARRAY_SIZE];
    for (uint j = 0; j < ARRAY_SIZE; ++j) arr[j] = table[(gid + j) & (TABLE_SIZE - 1)];
    uint i = gid % ARRAY_SIZE;
    float acc0 = 0.0f, acc1 = 0.0f, acc2 = 0.0f, acc3 = 0.0f;
    UNROLLED_4(PRIVATE_READ)
    SUM_OUT(sums, gid);
}

// ---- 2-D: ITEMS texels down one column of a width x rows image per work-item -------------------
#define COLUMN_READ(acc, k, load) { const uint row = first_row + (k); if (row < rows) acc += load; }
#define BUFFER_READ(acc, k) COLUMN_READ(acc, k, image[row * width + column])
#define IMAGE_READ(acc, k) COLUMN_READ(acc, k, read_imagef(image, SAMPLER, (int2)(column, row)).x)

__constant sampler_t SAMPLER = CLK_NORMALIZED_COORDS_FALSE | CLK_ADDRESS_CLAMP_TO_EDGE | CLK_FILTER_NEAREST;

__kernel __attribute__((reqd_work_group_size(GROUP_X, GROUP_Y, 1)))
void read_buffer_2d(const __global float* image, __global float* sums, const uint width, const uint rows) {
    const uint column = get_global_id(0), block = get_global_id(1), first_row = block * ITEMS;
    if (column >= width || first_row >= rows) return;
    float acc0 = 0.0f, acc1 = 0.0f, acc2 = 0.0f, acc3 = 0.0f;
    UNROLLED_4(BUFFER_READ)
    SUM_OUT(sums, block * width + column);
}

__kernel __attribute__((reqd_work_group_size(GROUP_X, GROUP_Y, 1)))
void read_image_2d(__read_only image2d_t image, __global float* sums, const uint width, const uint rows) {
    const uint column = get_global_id(0), block = get_global_id(1), first_row = block * ITEMS;
    if (column >= width || first_row >= rows) return;
    float acc0 = 0.0f, acc1 = 0.0f, acc2 = 0.0f, acc3 = 0.0f;
    UNROLLED_4(IMAGE_READ)
    SUM_OUT(sums, block * width + column);
}
