#version 430
// Reductions (sum / min / max / dot) of float32 vectors: the GLSL twin of reduce.cl.
// Injected after #version: OP (0 sum, 1 min, 2 max, 3 dot), LOCAL_SIZE, ITEMS_PER_THREAD,
// ACCESS_CONTIGUOUS (0 grid-stride, 1 one chunk per work-item), FINISH_ATOMIC (0 / 1),
// USE_SUBGROUPS (0 / 1), FLOAT_ATOMIC_ADD (1: atomicAdd(float) of GL_NV_shader_atomic_float,
// 0: a compare-and-swap loop), and exactly one entry: KERNEL_ATOMIC, KERNEL_TREE, KERNEL_COARSE,
// KERNEL_VEC4, KERNEL_SUBGROUP, KERNEL_PRIVATE or KERNEL_PARTIALS (pass 2 of the two-pass
// variants). Uniforms: n (elements, or whole vec4s for KERNEL_VEC4 and KERNEL_PRIVATE, which also
// take n_total, the element count, for their scalar tail) and group_count (the real number of
// work-groups: the host folds them into a 2-D dispatch, see flat_group()).
// Bindings: 0 x (or the partials for KERNEL_PARTIALS), 1 y (dot only), 2 the output. Uniform
// partial_offset: the first partial this dispatch writes (0 but for the later chunks of an input).
// LOCAL_EXTRA_WORDS (KERNEL_TREE only, default 0): floats of shared memory a work-group reserves
// beyond its scratch, the local_extra axis (a compile-time size: GLSL has no runtime shared sizes).

#ifndef LOCAL_EXTRA_WORDS
#define LOCAL_EXTRA_WORDS 0
#endif

#if defined(KERNEL_SUBGROUP)
#extension GL_KHR_shader_subgroup_basic : require
#extension GL_KHR_shader_subgroup_arithmetic : require
#endif
#if FLOAT_ATOMIC_ADD
#extension GL_NV_shader_atomic_float : require
#endif
#if FLOAT_ATOMIC_ADD && (OP == 1 || OP == 2)
#error "FLOAT_ATOMIC_ADD is an add: min and max take the compare-and-swap loop"
#endif

layout(local_size_x = LOCAL_SIZE) in;

uniform uint n;
uniform uint group_count;
// Where this dispatch's partials start: the host holds an input past its chunk size in several
// buffers, one pass-1 dispatch each (the host's CHUNK_BYTES), all writing one partials array.
uniform uint partial_offset;

#define INF uintBitsToFloat(0x7F800000u)
#if OP == 1
#define IDENTITY INF
#define COMBINE(a, b) min((a), (b))
#elif OP == 2
#define IDENTITY (-INF)
#define COMBINE(a, b) max((a), (b))
#else
#define IDENTITY 0.0
#define COMBINE(a, b) ((a) + (b))
#endif

#if defined(KERNEL_VEC4) || defined(KERNEL_PRIVATE)
layout(std430, binding = 0) readonly buffer X { vec4 x[]; };
layout(std430, binding = 1) readonly buffer Y { vec4 y[]; };
// the same buffers as floats, for the elements past the last whole vec4 (n_total % 4 of them)
layout(std430, binding = 3) readonly buffer XS { float xs[]; };
layout(std430, binding = 4) readonly buffer YS { float ys[]; };
uniform uint n_total;
#if OP == 3
#define LOAD_SCALAR(i) (xs[(i)] * ys[(i)])
#else
#define LOAD_SCALAR(i) (xs[(i)])
#endif
float scalar_tail(float value) {
    for (uint i = 4u * n; i < n_total; ++i) value = COMBINE(value, LOAD_SCALAR(i));
    return value;
}
#else
layout(std430, binding = 0) readonly buffer X { float x[]; };
layout(std430, binding = 1) readonly buffer Y { float y[]; };
#endif

// The element fed into the reduction: x[i], or x[i] * y[i] for a dot product.
#if OP == 3
#define LOAD(i) (x[(i)] * y[(i)])
#else
#define LOAD(i) (x[(i)])
#endif

// The output is a float array, or its bits when the compare-and-swap loop needs uint words.
#if FLOAT_ATOMIC_ADD
layout(std430, binding = 2) buffer Out { float out_data[]; };
#define STORE(i, v) out_data[(i)] = (v)
void atomic_combine(float value) { atomicAdd(out_data[0], value); }
#else
layout(std430, binding = 2) buffer Out { uint out_data[]; };
#define STORE(i, v) out_data[(i)] = floatBitsToUint(v)
// Core GLSL has no float atomics: a compare-and-swap loop over the float's bits.
void atomic_combine(float value) {
    uint seen = out_data[0];
    while (true) {
        uint wanted = floatBitsToUint(COMBINE(uintBitsToFloat(seen), value));
        if (wanted == seen) return;  // min/max: nothing to change
        uint old = atomicCompSwap(out_data[0], seen, wanted);
        if (old == seen) return;
        seen = old;
    }
}
#endif

// Work-groups beyond GL_MAX_COMPUTE_WORK_GROUP_COUNT.x arrive as rows of a 2-D grid.
uint flat_group() { return gl_WorkGroupID.y * gl_NumWorkGroups.x + gl_WorkGroupID.x; }

// Smallest power of two >= LOCAL_SIZE, so the tree also works for non-power-of-two groups.
#define TREE_TOP (LOCAL_SIZE <= 32 ? 32 : LOCAL_SIZE <= 64 ? 64 : LOCAL_SIZE <= 128 ? 128 : \
                  LOCAL_SIZE <= 256 ? 256 : LOCAL_SIZE <= 512 ? 512 : 1024)

#if !defined(KERNEL_ATOMIC) && !defined(KERNEL_PRIVATE)
shared float scratch[LOCAL_SIZE];

// Work-group tree with sequential addressing; the result is valid in every invocation.
float group_reduce(float value) {
    uint lid = gl_LocalInvocationID.x;
    scratch[lid] = value;
    memoryBarrierShared();
    barrier();
    for (uint stride = uint(TREE_TOP) / 2u; stride > 0u; stride >>= 1) {
        if (lid < stride && lid + stride < uint(LOCAL_SIZE))
            scratch[lid] = COMBINE(scratch[lid], scratch[lid + stride]);
        memoryBarrierShared();
        barrier();
    }
    return scratch[0];
}

void write_group_result(uint group, float value) {
#if FINISH_ATOMIC
    if (gl_LocalInvocationID.x == 0u) atomic_combine(value);
#else
    if (gl_LocalInvocationID.x == 0u) STORE(partial_offset + group, value);
#endif
}
#endif

// Index of the k-th element a work-item folds, for either access pattern.
#if ACCESS_CONTIGUOUS
#define ELEMENT(gid, k, stride) ((gid) * uint(ITEMS_PER_THREAD) + uint(k))
#else
#define ELEMENT(gid, k, stride) ((gid) + uint(k) * (stride))
#endif
// Whether every element a work-item folds is in range (its last one is its largest). Such a
// work-item (all but the tail's) takes a loop with no bounds checks: NVIDIA's GL compiler issues
// guarded loads one at a time. On an H100 at 2^28 (both at full clock) the unguarded loop took
// coarsened strided from 0.849 to 0.490 ms and subgroup from 0.858 to 0.490; NVIDIA's OpenCL
// compiler batches either.
#define WHOLE_CHUNK(gid, stride) (ELEMENT(gid, ITEMS_PER_THREAD - 1, stride) < n)

#if defined(KERNEL_ATOMIC)
void main() {
    uint group = flat_group();
    if (group >= group_count) return;  // the padding of the 2-D grid
    uint i = group * uint(LOCAL_SIZE) + gl_LocalInvocationID.x;
    if (i < n) atomic_combine(LOAD(i));
}

#elif defined(KERNEL_TREE)
#if LOCAL_EXTRA_WORDS > 0
shared float pad[LOCAL_EXTRA_WORDS];  // the local_extra pad (see main)
#endif
// Pass 1 of the tree: each work-item adds two elements while loading (Harris kernel 4).
void main() {
    uint group = flat_group();
    if (group >= group_count) return;  // uniform per work-group, so the barriers stay legal
    uint base = group * uint(2 * LOCAL_SIZE) + gl_LocalInvocationID.x;
    float value = base < n ? LOAD(base) : IDENTITY;
    if (base + uint(LOCAL_SIZE) < n) value = COMBINE(value, LOAD(base + uint(LOCAL_SIZE)));
#if LOCAL_EXTRA_WORDS > 0
    // The pad kept alive as in reduce.cl: one word at an index known only at run time, stored and
    // read back under a test on the uniform n that the compiler cannot decide and that never holds
    // (n <= 2^28). An unused shared variable is removed before its size is counted.
    if (n == 0xFFFFFFFFu) {
        pad[(gl_LocalInvocationID.x + n) % uint(LOCAL_EXTRA_WORDS)] = value;
        value = COMBINE(value, pad[(gl_LocalInvocationID.x + 1u) % uint(LOCAL_EXTRA_WORDS)]);
    }
#endif
    float total = group_reduce(value);
    if (gl_LocalInvocationID.x == 0u) STORE(partial_offset + group, total);
}

#elif defined(KERNEL_COMPENSATED) || defined(KERNEL_COMPENSATED_PAIRS)
// Compensated sum (Ogita, Rump & Oishi 2005, "Sum2"), as reduce.cl: Knuth's TwoSum on every
// addition, the errors summed apart. `precise` keeps the compiler from simplifying the TwoSum
// algebra away. Pass 1 writes one (sum, error) pair per invocation to binding 5; pass 2 folds
// them (binding 5 in, binding 2 the result).
layout(std430, binding = 5) buffer Pairs { vec2 pairs[]; };
vec2 two_sum(float a, float b) {
    precise float s = a + b;
    precise float z = s - a;
    precise float e = (a - (s - z)) + (b - z);
    return vec2(s, e);
}
#if defined(KERNEL_COMPENSATED)
void main() {
    uint group = flat_group();
    if (group >= group_count) return;
    uint gid = group * uint(LOCAL_SIZE) + gl_LocalInvocationID.x;
    uint stride = group_count * uint(LOCAL_SIZE);
    precise float sum = 0.0, err = 0.0;
    for (int k = 0; k < ITEMS_PER_THREAD; ++k) {
        uint i = ELEMENT(gid, k, stride);
        if (i < n) {
            vec2 t = two_sum(sum, LOAD(i));
            sum = t.x;
            err += t.y;
        }
    }
    pairs[partial_offset + gid] = vec2(sum, err);
}
#else
shared vec2 pair_scratch[LOCAL_SIZE];
void main() {
    uint lid = gl_LocalInvocationID.x;
    precise float sum = 0.0, err = 0.0;
    for (uint i = lid; i < n; i += uint(LOCAL_SIZE)) {
        vec2 t = two_sum(sum, pairs[i].x);
        sum = t.x;
        err += t.y + pairs[i].y;
    }
    pair_scratch[lid] = vec2(sum, err);
    memoryBarrierShared();
    barrier();
    for (uint stride = uint(TREE_TOP) / 2u; stride > 0u; stride >>= 1) {
        if (lid < stride && lid + stride < uint(LOCAL_SIZE)) {
            vec2 a = pair_scratch[lid], b = pair_scratch[lid + stride];
            vec2 t = two_sum(a.x, b.x);
            precise float e = a.y + b.y + t.y;
            pair_scratch[lid] = vec2(t.x, e);
        }
        memoryBarrierShared();
        barrier();
    }
    if (lid == 0u) STORE(0, pair_scratch[0].x + pair_scratch[0].y);
}
#endif

#elif defined(KERNEL_PARTIALS)
// Pass 2 of every two-pass variant: one work-group folds the n partials (dot is a sum now).
void main() {
    float value = IDENTITY;
    for (uint i = gl_LocalInvocationID.x; i < n; i += uint(LOCAL_SIZE))
        value = COMBINE(value, x[i]);
    float total = group_reduce(value);
    if (gl_LocalInvocationID.x == 0u) STORE(0, total);
}

#elif defined(KERNEL_COARSE)
// Coarsened loop with four independent accumulators (so adds overlap), then the tree. Element
// k goes to accumulator k % 4 as in reduce.cl; the four are spelled out so no compiler has to
// index a private array dynamically.
void main() {
    uint group = flat_group();
    if (group >= group_count) return;
    uint gid = group * uint(LOCAL_SIZE) + gl_LocalInvocationID.x;
    uint stride = group_count * uint(LOCAL_SIZE);
    float acc0 = IDENTITY, acc1 = IDENTITY, acc2 = IDENTITY, acc3 = IDENTITY;
    if (WHOLE_CHUNK(gid, stride)) {
        for (int k = 0; k < ITEMS_PER_THREAD; k += 4) {
            acc0 = COMBINE(acc0, LOAD(ELEMENT(gid, k, stride)));
            if (k + 1 < ITEMS_PER_THREAD) acc1 = COMBINE(acc1, LOAD(ELEMENT(gid, k + 1, stride)));
            if (k + 2 < ITEMS_PER_THREAD) acc2 = COMBINE(acc2, LOAD(ELEMENT(gid, k + 2, stride)));
            if (k + 3 < ITEMS_PER_THREAD) acc3 = COMBINE(acc3, LOAD(ELEMENT(gid, k + 3, stride)));
        }
    } else for (int k = 0; k < ITEMS_PER_THREAD; k += 4) {
        uint i0 = ELEMENT(gid, k, stride), i1 = ELEMENT(gid, k + 1, stride);
        uint i2 = ELEMENT(gid, k + 2, stride), i3 = ELEMENT(gid, k + 3, stride);
        if (i0 < n) acc0 = COMBINE(acc0, LOAD(i0));
        if (k + 1 < ITEMS_PER_THREAD && i1 < n) acc1 = COMBINE(acc1, LOAD(i1));
        if (k + 2 < ITEMS_PER_THREAD && i2 < n) acc2 = COMBINE(acc2, LOAD(i2));
        if (k + 3 < ITEMS_PER_THREAD && i3 < n) acc3 = COMBINE(acc3, LOAD(i3));
    }
    float value = COMBINE(COMBINE(COMBINE(acc0, acc1), acc2), acc3);
    write_group_result(group, group_reduce(value));
}

#elif defined(KERNEL_VEC4)
// vec4 loads: n = vectors; the four lanes are four accumulators.
void main() {
    uint group = flat_group();
    if (group >= group_count) return;
    uint gid = group * uint(LOCAL_SIZE) + gl_LocalInvocationID.x;
    uint stride = group_count * uint(LOCAL_SIZE);
    vec4 acc = vec4(IDENTITY);
    if (WHOLE_CHUNK(gid, stride)) {
        for (int k = 0; k < ITEMS_PER_THREAD; ++k) acc = COMBINE(acc, LOAD(ELEMENT(gid, k, stride)));
    } else for (int k = 0; k < ITEMS_PER_THREAD; ++k) {
        uint i = ELEMENT(gid, k, stride);
        if (i < n) acc = COMBINE(acc, LOAD(i));
    }
    float value = COMBINE(COMBINE(acc.x, acc.y), COMBINE(acc.z, acc.w));
    if (gid == 0u) value = scalar_tail(value);
    write_group_result(group, group_reduce(value));
}

#elif defined(KERNEL_PRIVATE)
// Private memory only: vec4 loads into four vec4 accumulators, no shared memory and no
// barriers; every work-item writes its own partial (CPU devices run this as one tight loop).
void main() {
    uint group = flat_group();
    if (group >= group_count) return;
    uint gid = group * uint(LOCAL_SIZE) + gl_LocalInvocationID.x;
    uint stride = group_count * uint(LOCAL_SIZE);
    vec4 acc0 = vec4(IDENTITY), acc1 = acc0, acc2 = acc0, acc3 = acc0;
    int k = 0;
    for (; k + 3 < ITEMS_PER_THREAD; k += 4) {
        uint i0 = ELEMENT(gid, k, stride), i1 = ELEMENT(gid, k + 1, stride);
        uint i2 = ELEMENT(gid, k + 2, stride), i3 = ELEMENT(gid, k + 3, stride);
        if (i3 < n) {
            acc0 = COMBINE(acc0, LOAD(i0)); acc1 = COMBINE(acc1, LOAD(i1));
            acc2 = COMBINE(acc2, LOAD(i2)); acc3 = COMBINE(acc3, LOAD(i3));
        } else {
            if (i0 < n) acc0 = COMBINE(acc0, LOAD(i0));
            if (i1 < n) acc1 = COMBINE(acc1, LOAD(i1));
            if (i2 < n) acc2 = COMBINE(acc2, LOAD(i2));
        }
    }
    for (; k < ITEMS_PER_THREAD; ++k) {
        uint i = ELEMENT(gid, k, stride);
        if (i < n) acc0 = COMBINE(acc0, LOAD(i));
    }
    vec4 acc = COMBINE(COMBINE(acc0, acc1), COMBINE(acc2, acc3));
    float value = COMBINE(COMBINE(acc.x, acc.y), COMBINE(acc.z, acc.w));
    if (gid == 0u) value = scalar_tail(value);
    STORE(partial_offset + gid, value);
}

#elif defined(KERNEL_SUBGROUP)
#if OP == 1
#define SUBGROUP_REDUCE subgroupMin
#elif OP == 2
#define SUBGROUP_REDUCE subgroupMax
#else
#define SUBGROUP_REDUCE subgroupAdd
#endif
// Grid-stride loop, subgroup reduction in registers, one shared slot per subgroup, then the tree.
void main() {
    uint group = flat_group();
    if (group >= group_count) return;
    uint lid = gl_LocalInvocationID.x;
    uint gid = group * uint(LOCAL_SIZE) + lid;
    uint stride = group_count * uint(LOCAL_SIZE);
    float value = IDENTITY;
    if (gid + uint(ITEMS_PER_THREAD - 1) * stride < n) {
        for (int k = 0; k < ITEMS_PER_THREAD; ++k) value = COMBINE(value, LOAD(gid + uint(k) * stride));
    } else for (int k = 0; k < ITEMS_PER_THREAD; ++k) {
        uint i = gid + uint(k) * stride;
        if (i < n) value = COMBINE(value, LOAD(i));
    }
    value = SUBGROUP_REDUCE(value);
    scratch[lid] = IDENTITY;
    memoryBarrierShared();
    barrier();
    if (gl_SubgroupInvocationID == 0u) scratch[gl_SubgroupID] = value;
    memoryBarrierShared();
    barrier();
    write_group_result(group, group_reduce(scratch[lid]));
}
#endif
