#version 430
// Device ceilings: the GLSL twin of ceiling.cl. Injected after #version: LOCAL_SIZE,
// ITEMS_PER_THREAD (vec4s per work-item), ACCESS_CONTIGUOUS (0 grid-stride, 1 one chunk per
// work-item), VECTOR_WIDTH (fma: 1 or 4 lanes per chain), FMA_ITERATIONS, FMA_CHAINS, FMA_M,
// FMA_C, and one entry: KERNEL_READ, KERNEL_COPY or KERNEL_FMA. Uniforms: n (vec4s for
// read/copy, threads for fma), passes (times read/copy stream the set; each pass hands every
// chunk to the next invocation, as in ceiling.cl), set_items (invocations covering the set once;
// more of them read it again, as ceiling.cl's replicas) and group_count (the real number of
// work-groups, folded by the host into a 2-D dispatch). Bindings: 0 input, 1 output.

layout(local_size_x = LOCAL_SIZE) in;

uniform uint n;
uniform uint passes;
uniform uint set_items;
uniform uint group_count;

// Work-groups beyond GL_MAX_COMPUTE_WORK_GROUP_COUNT.x arrive as rows of a 2-D grid.
uint flat_group() { return gl_WorkGroupID.y * gl_NumWorkGroups.x + gl_WorkGroupID.x; }

#if ACCESS_CONTIGUOUS
#define ELEMENT(owner, k, stride) ((owner) * uint(ITEMS_PER_THREAD) + uint(k))
#else
#define ELEMENT(owner, k, stride) ((owner) + uint(k) * (stride))
#endif

#if defined(KERNEL_READ)
layout(std430, binding = 0) readonly buffer X { vec4 x[]; };
layout(std430, binding = 1) writeonly buffer Partial { float partial[]; };

// Read-only stream: four vec4 accumulators per work-item; one partial sum out per work-item.
void main() {
    uint group = flat_group();
    if (group >= group_count) return;  // the padding of the 2-D grid
    uint gid = group * uint(LOCAL_SIZE) + gl_LocalInvocationID.x;
    uint stride = set_items, in_set = gid % stride;
    vec4 acc0 = vec4(0.0), acc1 = vec4(0.0), acc2 = vec4(0.0), acc3 = vec4(0.0);
    for (uint pass = 0u; pass < passes; ++pass) {
        uint owner = (in_set + pass) % stride;
        int k = 0;
        for (; k + 3 < ITEMS_PER_THREAD; k += 4) {
            uint i0 = ELEMENT(owner, k, stride), i1 = ELEMENT(owner, k + 1, stride);
            uint i2 = ELEMENT(owner, k + 2, stride), i3 = ELEMENT(owner, k + 3, stride);
            if (i3 < n) {
                acc0 += x[i0]; acc1 += x[i1]; acc2 += x[i2]; acc3 += x[i3];
            } else {
                if (i0 < n) acc0 += x[i0];
                if (i1 < n) acc1 += x[i1];
                if (i2 < n) acc2 += x[i2];
            }
        }
        for (; k < ITEMS_PER_THREAD; ++k) {
            uint i = ELEMENT(owner, k, stride);
            if (i < n) acc0 += x[i];
        }
    }
    vec4 s = (acc0 + acc1) + (acc2 + acc3);
    partial[gid] = (s.x + s.y) + (s.z + s.w);
}

#elif defined(KERNEL_COPY)
layout(std430, binding = 0) readonly buffer X { vec4 x[]; };
layout(std430, binding = 1) writeonly buffer Y { vec4 y[]; };

// Read + write stream.
void main() {
    uint group = flat_group();
    if (group >= group_count) return;
    uint gid = group * uint(LOCAL_SIZE) + gl_LocalInvocationID.x;
    uint stride = set_items, in_set = gid % stride;
    for (uint pass = 0u; pass < passes; ++pass) {
        uint owner = (in_set + pass) % stride;
        for (int k = 0; k < ITEMS_PER_THREAD; ++k) {
            uint i = ELEMENT(owner, k, stride);
            if (i < n) y[i] = x[i];
        }
    }
}

#elif defined(KERNEL_FMA)
layout(std430, binding = 0) readonly buffer X { float x[]; };
layout(std430, binding = 1) writeonly buffer Out { float out_data[]; };

#if VECTOR_WIDTH == 4
#define FTYPE vec4
#define LANES (vec4(0.0, 1.0, 2.0, 3.0) * 0.0625)
#define HSUM(v) (((v).x + (v).y) + ((v).z + (v).w))
#else
#define FTYPE float
#define LANES 0.0
#define HSUM(v) (v)
#endif
// Compute: FMA_CHAINS independent chains of VECTOR_WIDTH lanes, a <- a * m + c, FMA_ITERATIONS
// steps each.
void main() {
    uint group = flat_group();
    uint gid = group * uint(LOCAL_SIZE) + gl_LocalInvocationID.x;
    if (group >= group_count || gid >= n) return;
    FTYPE a[FMA_CHAINS];
    for (int c = 0; c < FMA_CHAINS; ++c) a[c] = FTYPE(x[gid] + 0.125 * float(c)) + LANES;
    for (int it = 0; it < FMA_ITERATIONS; ++it)
        // as ceiling.cl: a multiply-add the compiler may contract (fma() is a libm call on
        // CPUs without FMA units)
        for (int c = 0; c < FMA_CHAINS; ++c) a[c] = a[c] * FMA_M + FMA_C;
    FTYPE total = FTYPE(0.0);
    for (int c = 0; c < FMA_CHAINS; ++c) total += a[c];
    out_data[gid] = HSUM(total);
}
#endif
