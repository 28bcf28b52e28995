// Device ceilings. Injected (-D): LOCAL_SIZE, ITEMS_PER_THREAD (vectors per work-item), VECTOR_WIDTH,
// ACCESS_CONTIGUOUS (0 grid-stride, 1 one chunk per work-item), FMA_ITERATIONS, FMA_CHAINS,
// FMA_M, FMA_C.
// read and copy stream the working set `passes` times per launch (a runtime argument): a small
// working set then measures its cache level's bandwidth instead of the launch overhead. Each
// pass hands every chunk to the next work-item (chunk = (gid + pass) mod set_items), so no pass
// reads what the work-item read before and nothing can be kept in registers across passes.
// set_items work-items cover the set once; a launch of several times that many (replicas, a
// GPU's small sets) has every replica read the whole set, so the set's cache level is read by
// enough work-groups to fill the device.

#if ACCESS_CONTIGUOUS
#define ELEMENT(owner, k, stride) ((owner) * ITEMS_PER_THREAD + (k))
#else
#define ELEMENT(owner, k, stride) ((owner) + (k) * (stride))
#endif

#if VECTOR_WIDTH == 1
#define VTYPE float
#else
#define VTYPE_(w) float##w
#define VTYPE_W(w) VTYPE_(w)
#define VTYPE VTYPE_W(VECTOR_WIDTH)
#endif

inline float horizontal4(float4 v) { return (v.x + v.y) + (v.z + v.w); }
#if VECTOR_WIDTH == 16
inline float horizontal(float16 v) { const float8 h = v.lo + v.hi; return horizontal4(h.lo + h.hi); }
#elif VECTOR_WIDTH == 8
inline float horizontal(float8 v) { return horizontal4(v.lo + v.hi); }
#elif VECTOR_WIDTH == 4
inline float horizontal(float4 v) { return horizontal4(v); }
#elif VECTOR_WIDTH == 2
inline float horizontal(float2 v) { return v.x + v.y; }
#else
inline float horizontal(float v) { return v; }
#endif

// Read-only stream: four vector accumulators per work-item; one partial sum out per work-item.
__kernel __attribute__((reqd_work_group_size(LOCAL_SIZE, 1, 1)))
void ceiling_read(const __global VTYPE* x, __global float* partial, const unsigned int n4,
                  const unsigned int passes, const unsigned int set_items) {
    const size_t gid = get_global_id(0), stride = set_items, in_set = gid % stride;
    VTYPE acc0 = 0.0f, acc1 = 0.0f, acc2 = 0.0f, acc3 = 0.0f;
    for (unsigned int pass = 0; pass < passes; ++pass) {
        const size_t owner = (in_set + pass) % stride;
        int k = 0;
        for (; k + 3 < ITEMS_PER_THREAD; k += 4) {
            const size_t i0 = ELEMENT(owner, k, stride), i1 = ELEMENT(owner, k + 1, stride);
            const size_t i2 = ELEMENT(owner, k + 2, stride), i3 = ELEMENT(owner, k + 3, stride);
            if (i3 < n4) {
                acc0 += x[i0]; acc1 += x[i1]; acc2 += x[i2]; acc3 += x[i3];
            } else {
                if (i0 < n4) acc0 += x[i0];
                if (i1 < n4) acc1 += x[i1];
                if (i2 < n4) acc2 += x[i2];
            }
        }
        for (; k < ITEMS_PER_THREAD; ++k) {
            const size_t i = ELEMENT(owner, k, stride);
            if (i < n4) acc0 += x[i];
        }
    }
    partial[gid] = horizontal((acc0 + acc1) + (acc2 + acc3));
}

// Read + write stream.
__kernel __attribute__((reqd_work_group_size(LOCAL_SIZE, 1, 1)))
void ceiling_copy(const __global VTYPE* x, __global VTYPE* y, const unsigned int n4, const unsigned int passes,
                  const unsigned int set_items) {
    const size_t gid = get_global_id(0), stride = set_items, in_set = gid % stride;
    for (unsigned int pass = 0; pass < passes; ++pass) {
        const size_t owner = (in_set + pass) % stride;
        for (int k = 0; k < ITEMS_PER_THREAD; ++k) {
            const size_t i = ELEMENT(owner, k, stride);
            if (i < n4) y[i] = x[i];
        }
    }
}

// Compute: FMA_CHAINS independent chains of VECTOR_WIDTH lanes, a <- a * m + c, FMA_ITERATIONS
// steps each: enough independent multiply-adds to cover the FMA latency on every SIMD unit.
__kernel __attribute__((reqd_work_group_size(LOCAL_SIZE, 1, 1)))
void ceiling_fma(const __global float* x, __global float* out, const unsigned int n) {
    const size_t gid = get_global_id(0);
    if (gid >= n) return;
#if VECTOR_WIDTH == 1
    const VTYPE lanes = 0.0f;
#elif VECTOR_WIDTH == 2
    const VTYPE lanes = (VTYPE)(0.0f, 1.0f) * 0.0625f;
#elif VECTOR_WIDTH == 4
    const VTYPE lanes = (VTYPE)(0.0f, 1.0f, 2.0f, 3.0f) * 0.0625f;
#elif VECTOR_WIDTH == 8
    const VTYPE lanes = (VTYPE)(0.0f, 1.0f, 2.0f, 3.0f, 4.0f, 5.0f, 6.0f, 7.0f) * 0.0625f;
#else
    const VTYPE lanes = (VTYPE)(0.0f, 1.0f, 2.0f, 3.0f, 4.0f, 5.0f, 6.0f, 7.0f, 8.0f, 9.0f, 10.0f, 11.0f, 12.0f,
                                13.0f, 14.0f, 15.0f) * 0.0625f;
#endif
    // The chain loops are unrolled so that a[] lives in registers: rolled, PoCL 3.1 kept it in
    // memory and reached 120 GFLOP/s where the unrolled chains reach 400 on the same two cores.
    VTYPE a[FMA_CHAINS];
#pragma unroll
    for (int c = 0; c < FMA_CHAINS; ++c) a[c] = x[gid] + 0.125f * c + lanes;
    for (int it = 0; it < FMA_ITERATIONS; ++it) {
#pragma unroll
        for (int c = 0; c < FMA_CHAINS; ++c) a[c] = a[c] * FMA_M + FMA_C;  // PoCL 3.0 lowered fma() to a slow libm call; contraction is allowed
    }
    VTYPE total = 0.0f;
#pragma unroll
    for (int c = 0; c < FMA_CHAINS; ++c) total += a[c];
    out[gid] = horizontal(total);
}
