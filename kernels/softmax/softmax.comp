#version 430
// Row-wise softmax: the GLSL twin of softmax.cl (read that file for the algorithms).
// Injected after #version: LOCAL_SIZE, TREE_TOP (the smallest power of two >= LOCAL_SIZE), ONLINE
// (0 three-pass, 1 online), ROW_PER_GROUP (1 a work-group per row, 0 an invocation per row).
// Uniforms: rows, cols, group_count (work-groups: the host folds them into a 2-D dispatch).
// Bindings: 0 the input matrix, 1 the output. exp is GLSL's, specified to (3 + 2|x|) ulp.

layout(local_size_x = LOCAL_SIZE) in;

uniform uint rows;
uniform uint cols;
uniform uint group_count;

layout(std430, binding = 0) readonly buffer In { float x[]; };
layout(std430, binding = 1) writeonly buffer Out { float y[]; };

// The lowest finite float (see softmax.cl: an empty share merges as (LOWEST, 0), never NaN).
#define LOWEST uintBitsToFloat(0xFF7FFFFFu)

// One element into the running pair (m, d), and the merge of two pairs, as in softmax.cl.
#define ONLINE_STEP(m, d, v) { \
    float v_ = (v); \
    float hi_ = max(m, v_); \
    float e_ = exp(min(m, v_) - hi_); \
    d = v_ > m ? d * e_ + 1.0 : d + e_; \
    m = hi_; }

#define MERGE(m, d, m2, d2) { \
    float hi_ = max(m, m2); \
    float e_ = exp(min(m, m2) - hi_); \
    d = m2 > m ? d * e_ + d2 : d + d2 * e_; \
    m = hi_; }

uint flat_group() { return gl_WorkGroupID.y * gl_NumWorkGroups.x + gl_WorkGroupID.x; }

#if ROW_PER_GROUP
#if ONLINE
shared float s_max[LOCAL_SIZE];
shared float s_sum[LOCAL_SIZE];
#else
// The max tree and the sum tree each have their own array. Sharing one (as softmax.cl does, with a
// barrier after reading the max) gave wrong row sums on NVIDIA's GL driver at local_size=64 and 1000
// columns while the online variant, whose two arrays are never reused, verified: no array is
// written again here once it has been read.
shared float s_max[LOCAL_SIZE];
shared float s_sum[LOCAL_SIZE];

// Trees over the group's values (sequential addressing); every invocation gets the result. The
// partner index is clamped: llvmpipe runs invocations as SIMD lanes and loads it even where the
// guard is false.
float group_max(float value, uint lid) {
    s_max[lid] = value;
    barrier();
    for (uint stride = uint(TREE_TOP) / 2u; stride > 0u; stride >>= 1) {
        uint other = min(lid + stride, uint(LOCAL_SIZE - 1));
        if (lid < stride && lid + stride < uint(LOCAL_SIZE)) s_max[lid] = max(s_max[lid], s_max[other]);
        barrier();
    }
    return s_max[0];
}

float group_sum(float value, uint lid) {
    s_sum[lid] = value;
    barrier();
    for (uint stride = uint(TREE_TOP) / 2u; stride > 0u; stride >>= 1) {
        uint other = min(lid + stride, uint(LOCAL_SIZE - 1));
        if (lid < stride && lid + stride < uint(LOCAL_SIZE)) s_sum[lid] += s_sum[other];
        barrier();
    }
    return s_sum[0];
}
#endif

void main() {
    uint group = flat_group();
    if (group >= group_count) return;  // the whole group leaves together: no barrier is split
    uint lid = gl_LocalInvocationID.x, base = group * cols;
#if ONLINE
    float m = LOWEST, d = 0.0;
    for (uint j = lid; j < cols; j += uint(LOCAL_SIZE)) ONLINE_STEP(m, d, x[base + j]);
    s_max[lid] = m;
    s_sum[lid] = d;
    barrier();
    for (uint stride = uint(TREE_TOP) / 2u; stride > 0u; stride >>= 1) {
        uint other = min(lid + stride, uint(LOCAL_SIZE - 1));
        if (lid < stride && lid + stride < uint(LOCAL_SIZE)) {
            MERGE(m, d, s_max[other], s_sum[other]);
            s_max[lid] = m;
            s_sum[lid] = d;
        }
        barrier();
    }
    float row_max = s_max[0];
    float inv = 1.0 / s_sum[0];
#else
    float m = LOWEST;
    for (uint j = lid; j < cols; j += uint(LOCAL_SIZE)) m = max(m, x[base + j]);
    float row_max = group_max(m, lid);
    float s = 0.0;
    for (uint j = lid; j < cols; j += uint(LOCAL_SIZE)) s += exp(x[base + j] - row_max);
    float inv = 1.0 / group_sum(s, lid);
#endif
    for (uint j = lid; j < cols; j += uint(LOCAL_SIZE)) y[base + j] = exp(x[base + j] - row_max) * inv;
}

#else  // an invocation per row
void main() {
    uint group = flat_group();
    if (group >= group_count) return;
    uint r = group * uint(LOCAL_SIZE) + gl_LocalInvocationID.x;
    if (r >= rows) return;
    uint base = r * cols;
#if ONLINE
    float row_max = LOWEST, d = 0.0;
    for (uint j = 0u; j < cols; ++j) ONLINE_STEP(row_max, d, x[base + j]);
    float inv = 1.0 / d;
#else
    float row_max = LOWEST;
    for (uint j = 0u; j < cols; ++j) row_max = max(row_max, x[base + j]);
    float s = 0.0;
    for (uint j = 0u; j < cols; ++j) s += exp(x[base + j] - row_max);
    float inv = 1.0 / s;
#endif
    for (uint j = 0u; j < cols; ++j) y[base + j] = exp(x[base + j] - row_max) * inv;
}
#endif
