// Device ceilings. Injected (-D): LOCAL_SIZE, ITEMS_PER_THREAD (vectors per work-item), VECTOR_WIDTH,
// ACCESS_CONTIGUOUS (0 grid-stride, 1 one chunk per work-item), FMA_ITERATIONS, FMA_CHAINS,
// FMA_M, FMA_C.

#if ACCESS_CONTIGUOUS
#define ELEMENT(gid, k, stride) ((gid) * ITEMS_PER_THREAD + (k))
#else
#define ELEMENT(gid, k, stride) ((gid) + (k) * (stride))
#endif

#define VTYPE_(w) float##w
#define VTYPE_W(w) VTYPE_(w)
#define VTYPE VTYPE_W(VECTOR_WIDTH)

inline float horizontal4(float4 v) { return (v.x + v.y) + (v.z + v.w); }
#if VECTOR_WIDTH == 16
inline float horizontal(float16 v) { const float8 h = v.lo + v.hi; return horizontal4(h.lo + h.hi); }
#elif VECTOR_WIDTH == 8
inline float horizontal(float8 v) { return horizontal4(v.lo + v.hi); }
#else
inline float horizontal(float4 v) { return horizontal4(v); }
#endif

// Read-only stream: four vector accumulators per work-item; one partial sum out per work-item.
__kernel __attribute__((reqd_work_group_size(LOCAL_SIZE, 1, 1)))
void ceiling_read(const __global VTYPE* x, __global float* partial, const unsigned int n4) {
    const size_t gid = get_global_id(0), stride = get_global_size(0);
    VTYPE acc0 = 0.0f, acc1 = 0.0f, acc2 = 0.0f, acc3 = 0.0f;
    int k = 0;
    for (; k + 3 < ITEMS_PER_THREAD; k += 4) {
        const size_t i0 = ELEMENT(gid, k, stride), i1 = ELEMENT(gid, k + 1, stride);
        const size_t i2 = ELEMENT(gid, k + 2, stride), i3 = ELEMENT(gid, k + 3, stride);
        if (i3 < n4) {
            acc0 += x[i0]; acc1 += x[i1]; acc2 += x[i2]; acc3 += x[i3];
        } else {
            if (i0 < n4) acc0 += x[i0];
            if (i1 < n4) acc1 += x[i1];
            if (i2 < n4) acc2 += x[i2];
        }
    }
    for (; k < ITEMS_PER_THREAD; ++k) {
        const size_t i = ELEMENT(gid, k, stride);
        if (i < n4) acc0 += x[i];
    }
    partial[gid] = horizontal((acc0 + acc1) + (acc2 + acc3));
}

// Read + write stream.
__kernel __attribute__((reqd_work_group_size(LOCAL_SIZE, 1, 1)))
void ceiling_copy(const __global VTYPE* x, __global VTYPE* y, const unsigned int n4) {
    const size_t gid = get_global_id(0), stride = get_global_size(0);
    for (int k = 0; k < ITEMS_PER_THREAD; ++k) {
        const size_t i = ELEMENT(gid, k, stride);
        if (i < n4) y[i] = x[i];
    }
}

// Compute: FMA_CHAINS independent chains a <- a * m + c, FMA_ITERATIONS steps each.
__kernel __attribute__((reqd_work_group_size(LOCAL_SIZE, 1, 1)))
void ceiling_fma(const __global float* x, __global float* out, const unsigned int n) {
    const size_t gid = get_global_id(0);
    if (gid >= n) return;
    float a[FMA_CHAINS];
    for (int c = 0; c < FMA_CHAINS; ++c) a[c] = x[gid] + 0.125f * c;
    for (int it = 0; it < FMA_ITERATIONS; ++it)
        for (int c = 0; c < FMA_CHAINS; ++c) a[c] = a[c] * FMA_M + FMA_C;  // PoCL lowers fma() to a slow libm call; contraction is allowed
    float total = 0.0f;
    for (int c = 0; c < FMA_CHAINS; ++c) total += a[c];
    out[gid] = total;
}
