// Reductions (sum / min / max / dot) of float32 vectors.
// Injected by the harness (-D): OP (0 sum, 1 min, 2 max, 3 dot), LOCAL_SIZE, ITEMS_PER_THREAD,
// ACCESS_CONTIGUOUS (0 grid-stride, 1 one chunk per work-item), FINISH_ATOMIC (0 / 1),
// USE_SUBGROUPS (0 none, 1 cl_khr_subgroups, 2 NVIDIA inline-PTX warp shuffle), VECTOR_WIDTH,
// LOCAL_EXTRA_WORDS (reduce_tree's pad: floats of local memory a group reserves beyond its scratch),
// NV_FLOAT_ATOMICS (1 on NVIDIA: float atomic adds by inline PTX).

#ifndef LOCAL_EXTRA_WORDS
#define LOCAL_EXTRA_WORDS 0
#endif
#ifndef NV_FLOAT_ATOMICS
#define NV_FLOAT_ATOMICS 0
#endif

#if OP == 0
#define IDENTITY 0.0f
#define COMBINE(a, b) ((a) + (b))
#elif OP == 1
#define IDENTITY INFINITY
#define COMBINE(a, b) fmin((a), (b))
#elif OP == 2
#define IDENTITY (-INFINITY)
#define COMBINE(a, b) fmax((a), (b))
#else
#define IDENTITY 0.0f
#define COMBINE(a, b) ((a) + (b))
#endif

// The element fed into the reduction: x[i], or x[i] * y[i] for a dot product.
#if OP == 3
#define LOAD(i) (x[(i)] * y[(i)])
#define LOAD4(i) (((const __global float4*)x)[(i)] * ((const __global float4*)y)[(i)])
#else
#define LOAD(i) (x[(i)])
#define LOAD4(i) (((const __global float4*)x)[(i)])
#endif

#define ACCUMULATORS 4

// Smallest power of two >= LOCAL_SIZE, so the tree also works for non-power-of-two groups.
#define TREE_TOP (LOCAL_SIZE <= 32 ? 32 : LOCAL_SIZE <= 64 ? 64 : LOCAL_SIZE <= 128 ? 128 : \
                  LOCAL_SIZE <= 256 ? 256 : LOCAL_SIZE <= 512 ? 512 : 1024)

#if NV_FLOAT_ATOMICS && (OP == 0 || OP == 3)
// NVIDIA's OpenCL has no float atomics, but its GPUs add floats in L2: atom.global.add.f32 by inline
// PTX (the host defines NV_FLOAT_ATOMICS on NVIDIA only). The compare-and-swap loop below made a
// million work-items fight over one word: reduce/atomic sum at 2^20 ran past 120 s on an H100.
inline void atomic_combine(volatile __global float* target, float value) {
    float previous;
    asm volatile("atom.global.add.f32 %0, [%1], %2;" : "=f"(previous) : "l"(target), "f"(value) : "memory");
}
#else
// OpenCL 1.2 has no float atomics: a compare-and-swap loop over the float's bits.
inline void atomic_combine(volatile __global float* target, float value) {
    union { unsigned int u; float f; } seen, wanted;
    seen.f = *target;
    while (1) {
        wanted.f = COMBINE(seen.f, value);
        if (wanted.u == seen.u) return;  // min/max: nothing to change
        unsigned int old = atomic_cmpxchg((volatile __global unsigned int*)target, seen.u, wanted.u);
        if (old == seen.u) return;
        seen.u = old;
    }
}
#endif

// The elements past the last whole vector (n not a multiple of the width): work-item 0 adds them.
inline float scalar_tail(const __global float* x, const __global float* y, float value, size_t from,
                         unsigned int n) {
    for (size_t i = from; i < n; ++i) value = COMBINE(value, LOAD(i));
    return value;
}

// Work-group tree with sequential addressing; the result is valid in work-item 0.
inline float group_reduce(__local float* scratch, float value) {
    const int lid = get_local_id(0);
    scratch[lid] = value;
    barrier(CLK_LOCAL_MEM_FENCE);
    for (int stride = TREE_TOP / 2; stride > 0; stride >>= 1) {
        if (lid < stride && lid + stride < LOCAL_SIZE)
            scratch[lid] = COMBINE(scratch[lid], scratch[lid + stride]);
        barrier(CLK_LOCAL_MEM_FENCE);
    }
    return scratch[0];
}

inline void write_group_result(__global float* out, float value) {
#if FINISH_ATOMIC
    if (get_local_id(0) == 0) atomic_combine(out, value);
#else
    if (get_local_id(0) == 0) out[get_group_id(0)] = value;
#endif
}

__kernel void reduce_atomic(const __global float* x, const __global float* y,
                            volatile __global float* out, const unsigned int n) {
    const size_t i = get_global_id(0);
    if (i < n) atomic_combine(out, LOAD(i));
}

// Pass 1 of the tree: each work-item adds two elements while loading (Harris kernel 4).
__kernel __attribute__((reqd_work_group_size(LOCAL_SIZE, 1, 1)))
void reduce_tree(const __global float* x, const __global float* y, __global float* partials,
                 const unsigned int n) {
    __local float scratch[LOCAL_SIZE];
    const size_t base = get_group_id(0) * (2 * LOCAL_SIZE) + get_local_id(0);
    float value = base < n ? LOAD(base) : IDENTITY;
    if (base + LOCAL_SIZE < n) value = COMBINE(value, LOAD(base + LOCAL_SIZE));
#if LOCAL_EXTRA_WORDS > 0
    // The local_extra pad: local memory the group reserves but the reduction does not need, so that
    // fewer groups fit a compute unit. A __local array nothing reads is deleted by the compiler, and
    // one read only at constant indices may be split into scalars; so one word at an index known
    // only at run time is stored and read back, under a test the compiler cannot decide (n is a
    // kernel argument) and that never holds (n <= 2^28, the n axis's maximum). Not `0 * pad[i]`: a
    // multiply by zero folds away under fast math. The whole array stays, untouched at run time:
    // the kernel's CL_KERNEL_LOCAL_MEM_SIZE counts it (the tests check this).
    __local float pad[LOCAL_EXTRA_WORDS];
    if (n == 0xFFFFFFFFu) {
        pad[(get_local_id(0) + n) % LOCAL_EXTRA_WORDS] = value;
        value = COMBINE(value, pad[(get_local_id(0) + 1) % LOCAL_EXTRA_WORDS]);
    }
#endif
    const float total = group_reduce(scratch, value);
    if (get_local_id(0) == 0) partials[get_group_id(0)] = total;
}

// Pass 2 of every two-pass variant: one work-group folds the partials (no LOAD: dot is a sum now).
__kernel __attribute__((reqd_work_group_size(LOCAL_SIZE, 1, 1)))
void reduce_partials(const __global float* partials, __global float* out, const unsigned int m) {
    __local float scratch[LOCAL_SIZE];
    float value = IDENTITY;
    for (unsigned int i = get_local_id(0); i < m; i += LOCAL_SIZE)
        value = COMBINE(value, partials[i]);
    const float total = group_reduce(scratch, value);
    if (get_local_id(0) == 0) out[0] = total;
}

// Index of the k-th element a work-item folds, for either access pattern.
#if ACCESS_CONTIGUOUS
#define ELEMENT(gid, k, stride) ((gid) * ITEMS_PER_THREAD + (k))
#else
#define ELEMENT(gid, k, stride) ((gid) + (k) * (stride))
#endif

// Coarsened loop with several independent accumulators (so adds overlap), then the tree.
__kernel __attribute__((reqd_work_group_size(LOCAL_SIZE, 1, 1)))
void reduce_coarse(const __global float* x, const __global float* y, __global float* out,
                   const unsigned int n) {
    __local float scratch[LOCAL_SIZE];
    const size_t gid = get_global_id(0), stride = get_global_size(0);
    float acc[ACCUMULATORS];
    for (int a = 0; a < ACCUMULATORS; ++a) acc[a] = IDENTITY;
    for (int k = 0; k < ITEMS_PER_THREAD; ++k) {
        const size_t i = ELEMENT(gid, k, stride);
        if (i < n) acc[k % ACCUMULATORS] = COMBINE(acc[k % ACCUMULATORS], LOAD(i));
    }
    float value = acc[0];
    for (int a = 1; a < ACCUMULATORS; ++a) value = COMBINE(value, acc[a]);
    write_group_result(out, group_reduce(scratch, value));
}

// float4 loads: n4 = n / 4 vectors; the four lanes are four accumulators.
__kernel __attribute__((reqd_work_group_size(LOCAL_SIZE, 1, 1)))
void reduce_vec4(const __global float* x, const __global float* y, __global float* out,
                 const unsigned int n4, const unsigned int n) {
    __local float scratch[LOCAL_SIZE];
    const size_t gid = get_global_id(0), stride = get_global_size(0);
    float4 acc = (float4)(IDENTITY);
    for (int k = 0; k < ITEMS_PER_THREAD; ++k) {
        const size_t i = ELEMENT(gid, k, stride);
        if (i < n4) acc = COMBINE(acc, LOAD4(i));
    }
    float value = COMBINE(COMBINE(acc.x, acc.y), COMBINE(acc.z, acc.w));
    if (gid == 0) value = scalar_tail(x, y, value, 4 * (size_t)n4, n);
    write_group_result(out, group_reduce(scratch, value));
}

#if USE_SUBGROUPS == 1
#pragma OPENCL EXTENSION cl_khr_subgroups : enable
#if OP == 1
#define SUBGROUP_REDUCE sub_group_reduce_min
#elif OP == 2
#define SUBGROUP_REDUCE sub_group_reduce_max
#else
#define SUBGROUP_REDUCE sub_group_reduce_add
#endif
#define SUBGROUP_LOCAL_ID() get_sub_group_local_id()
#define SUBGROUP_ID() get_sub_group_id()
#elif USE_SUBGROUPS == 2
// NVIDIA's OpenCL has no cl_khr_subgroups: a warp shuffle through inline PTX (NVIDIA only).
inline float SUBGROUP_REDUCE(float value) {
    for (int offset = 16; offset > 0; offset >>= 1) {
        float other;
        asm volatile("shfl.sync.down.b32 %0, %1, %2, 0x1f, 0xffffffff;"
                     : "=f"(other) : "f"(value), "r"(offset));
        value = COMBINE(value, other);
    }
    return value;
}
#define SUBGROUP_LOCAL_ID() (get_local_id(0) & 31)
#define SUBGROUP_ID() (get_local_id(0) >> 5)
#endif

#if USE_SUBGROUPS
// Grid-stride loop, subgroup reduction in registers, one local slot per subgroup, then the tree.
__kernel __attribute__((reqd_work_group_size(LOCAL_SIZE, 1, 1)))
void reduce_subgroup(const __global float* x, const __global float* y, __global float* out,
                     const unsigned int n) {
    __local float scratch[LOCAL_SIZE];
    const size_t gid = get_global_id(0), stride = get_global_size(0);
    float value = IDENTITY;
    for (int k = 0; k < ITEMS_PER_THREAD; ++k) {
        const size_t i = gid + k * stride;
        if (i < n) value = COMBINE(value, LOAD(i));
    }
    value = SUBGROUP_REDUCE(value);
    const int lid = get_local_id(0);
    scratch[lid] = IDENTITY;
    barrier(CLK_LOCAL_MEM_FENCE);
    if (SUBGROUP_LOCAL_ID() == 0) scratch[SUBGROUP_ID()] = value;
    barrier(CLK_LOCAL_MEM_FENCE);
    write_group_result(out, group_reduce(scratch, scratch[lid]));
}
#endif

// Private memory only: VECTOR_WIDTH-wide loads (float4/8/16, aligned, no vload) into four vector
// accumulators; no local memory and no barriers; every work-item writes its own partial. On a CPU
// the widest vector matches the SIMD registers (float16 = AVX-512).
#define VTYPE_(w) float##w
#define VTYPE_W(w) VTYPE_(w)
#define VTYPE VTYPE_W(VECTOR_WIDTH)
#if OP == 3
#define LOADV(i) (((const __global VTYPE*)x)[(i)] * ((const __global VTYPE*)y)[(i)])
#else
#define LOADV(i) (((const __global VTYPE*)x)[(i)])
#endif

inline float horizontal4(float4 v) { return COMBINE(COMBINE(v.x, v.y), COMBINE(v.z, v.w)); }
#if VECTOR_WIDTH == 16
inline float horizontal(float16 v) {
    const float8 h = COMBINE(v.lo, v.hi);
    return horizontal4(COMBINE(h.lo, h.hi));
}
#elif VECTOR_WIDTH == 8
inline float horizontal(float8 v) { return horizontal4(COMBINE(v.lo, v.hi)); }
#else
inline float horizontal(float4 v) { return horizontal4(v); }
#endif

__kernel __attribute__((reqd_work_group_size(LOCAL_SIZE, 1, 1)))
void reduce_private(const __global float* x, const __global float* y, __global float* partials,
                    const unsigned int nv, const unsigned int n) {
    const size_t gid = get_global_id(0), stride = get_global_size(0);
    VTYPE acc0 = (VTYPE)(IDENTITY), acc1 = acc0, acc2 = acc0, acc3 = acc0;
    int k = 0;
    for (; k + 3 < ITEMS_PER_THREAD; k += 4) {
        const size_t i0 = ELEMENT(gid, k, stride), i1 = ELEMENT(gid, k + 1, stride);
        const size_t i2 = ELEMENT(gid, k + 2, stride), i3 = ELEMENT(gid, k + 3, stride);
        if (i3 < nv) {
            acc0 = COMBINE(acc0, LOADV(i0)); acc1 = COMBINE(acc1, LOADV(i1));
            acc2 = COMBINE(acc2, LOADV(i2)); acc3 = COMBINE(acc3, LOADV(i3));
        } else {
            if (i0 < nv) acc0 = COMBINE(acc0, LOADV(i0));
            if (i1 < nv) acc1 = COMBINE(acc1, LOADV(i1));
            if (i2 < nv) acc2 = COMBINE(acc2, LOADV(i2));
        }
    }
    for (; k < ITEMS_PER_THREAD; ++k) {
        const size_t i = ELEMENT(gid, k, stride);
        if (i < nv) acc0 = COMBINE(acc0, LOADV(i));
    }
    float value = horizontal(COMBINE(COMBINE(acc0, acc1), COMBINE(acc2, acc3)));
    if (gid == 0) value = scalar_tail(x, y, value, (size_t)VECTOR_WIDTH * nv, n);
    partials[gid] = value;
}

// ---- compensated sum (Ogita, Rump & Oishi 2005, "Sum2") ---------------------------------------
// Every addition is Knuth's error-free TwoSum: s + e equals a + b exactly. The rounding errors
// are summed apart and added at the end, so cancellation loses nothing the errors can carry.
// Only additions: no contraction to FMA can change them.
inline float2 two_sum(float a, float b) {
    const float s = a + b;
    const float z = s - a;
    return (float2)(s, (a - (s - z)) + (b - z));
}

// Pass 1: each work-item folds its items into (sum, error), one pair per work-item.
__kernel __attribute__((reqd_work_group_size(LOCAL_SIZE, 1, 1)))
void reduce_compensated(const __global float* x, const __global float* y, __global float2* pairs,
                        const unsigned int n) {
    const size_t gid = get_global_id(0), stride = get_global_size(0);
    float sum = 0.0f, err = 0.0f;
    for (int k = 0; k < ITEMS_PER_THREAD; ++k) {
        const size_t i = ELEMENT(gid, k, stride);
        if (i < n) {
            const float2 t = two_sum(sum, LOAD(i));
            sum = t.x;
            err += t.y;
        }
    }
    pairs[gid] = (float2)(sum, err);
}

// Pass 2: one work-group folds the pairs, sums by TwoSum and errors apart, then sum + error.
__kernel __attribute__((reqd_work_group_size(LOCAL_SIZE, 1, 1)))
void reduce_compensated_pairs(const __global float2* pairs, __global float* out, const unsigned int m) {
    __local float2 scratch[LOCAL_SIZE];
    const int lid = get_local_id(0);
    float sum = 0.0f, err = 0.0f;
    for (unsigned int i = lid; i < m; i += LOCAL_SIZE) {
        const float2 t = two_sum(sum, pairs[i].x);
        sum = t.x;
        err += t.y + pairs[i].y;
    }
    scratch[lid] = (float2)(sum, err);
    barrier(CLK_LOCAL_MEM_FENCE);
    for (int stride = TREE_TOP / 2; stride > 0; stride >>= 1) {
        if (lid < stride && lid + stride < LOCAL_SIZE) {
            const float2 a = scratch[lid], b = scratch[lid + stride];
            const float2 t = two_sum(a.x, b.x);
            scratch[lid] = (float2)(t.x, a.y + b.y + t.y);
        }
        barrier(CLK_LOCAL_MEM_FENCE);
    }
    if (lid == 0) out[0] = scratch[0].x + scratch[0].y;
}
