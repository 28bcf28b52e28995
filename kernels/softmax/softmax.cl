// Row-wise softmax of a row-major rows x cols float32 matrix: y = exp(x - max) / sum(exp(x - max)).
// Injected by the harness (-D): LOCAL_SIZE, TREE_TOP (the smallest power of two >= LOCAL_SIZE),
// ONLINE (0 three-pass: max, sum, normalise; 1 online: running max and rescaled sum, normalise),
// ROW_PER_GROUP (1: a work-group per row, partials merged by a tree in local memory; 0: a
// work-item per row).
// exp is OpenCL's full-precision exp (3 ulp), never native_exp: the check's bound relies on it.
// The element steps are macros, not inline functions: PoCL calls helpers out of line, once per use.

// The running max starts at the lowest finite float, not -INFINITY: a work-item whose share of the
// row is empty merges (m, d) = (LOWEST, 0), and exp(LOWEST - LOWEST) = 1 where -inf - -inf is NaN.
#define LOWEST (-FLT_MAX)

// One element into the running pair (m, d): d <- d exp(m - m') + exp(x - m'), m' = max(m, x). One
// of the two exps is exp(0) = 1, so only exp(lo - hi) is evaluated, and the select picks the side.
#define ONLINE_STEP(m, d, v) { \
    const float v_ = (v); \
    const float hi_ = v_ > (m) ? v_ : (m); \
    const float e_ = exp((v_ > (m) ? (m) : v_) - hi_); \
    (d) = v_ > (m) ? (d) * e_ + 1.0f : (d) + e_; \
    (m) = hi_; }

// The merge of two pairs by the same rule: (m, d) <- (max, d exp(m - max) + d2 exp(m2 - max)).
#define MERGE(m, d, m2, d2) { \
    const float hi_ = (m2) > (m) ? (m2) : (m); \
    const float e_ = exp(((m2) > (m) ? (m) : (m2)) - hi_); \
    (d) = (m2) > (m) ? (d) * e_ + (d2) : (d) + (d2) * e_; \
    (m) = hi_; }

#if ROW_PER_GROUP
// Tree over the group's values in local memory (sequential addressing); every work-item gets the
// result. The barrier at the end lets the scratch be reused by the next tree.
inline float group_max(__local float* scratch, float value) {
    const int lid = get_local_id(0);
    scratch[lid] = value;
    barrier(CLK_LOCAL_MEM_FENCE);
    for (int stride = TREE_TOP / 2; stride > 0; stride >>= 1) {
        if (lid < stride && lid + stride < LOCAL_SIZE) {
            const float other = scratch[lid + stride];
            scratch[lid] = other > scratch[lid] ? other : scratch[lid];
        }
        barrier(CLK_LOCAL_MEM_FENCE);
    }
    const float result = scratch[0];
    barrier(CLK_LOCAL_MEM_FENCE);
    return result;
}

inline float group_sum(__local float* scratch, float value) {
    const int lid = get_local_id(0);
    scratch[lid] = value;
    barrier(CLK_LOCAL_MEM_FENCE);
    for (int stride = TREE_TOP / 2; stride > 0; stride >>= 1) {
        if (lid < stride && lid + stride < LOCAL_SIZE) scratch[lid] += scratch[lid + stride];
        barrier(CLK_LOCAL_MEM_FENCE);
    }
    const float result = scratch[0];
    barrier(CLK_LOCAL_MEM_FENCE);
    return result;
}

__kernel __attribute__((reqd_work_group_size(LOCAL_SIZE, 1, 1)))
void softmax(const __global float* x, __global float* y, const unsigned int rows, const unsigned int cols) {
    const int lid = get_local_id(0);
    const size_t base = (size_t)get_group_id(0) * cols;
    const __global float* row = x + base;
#if ONLINE
    __local float s_max[LOCAL_SIZE];
    __local float s_sum[LOCAL_SIZE];
    float m = LOWEST, d = 0.0f;
    for (unsigned int j = lid; j < cols; j += LOCAL_SIZE) ONLINE_STEP(m, d, row[j]);
    s_max[lid] = m;
    s_sum[lid] = d;
    barrier(CLK_LOCAL_MEM_FENCE);
    for (int stride = TREE_TOP / 2; stride > 0; stride >>= 1) {
        if (lid < stride && lid + stride < LOCAL_SIZE) {
            MERGE(m, d, s_max[lid + stride], s_sum[lid + stride]);
            s_max[lid] = m;
            s_sum[lid] = d;
        }
        barrier(CLK_LOCAL_MEM_FENCE);
    }
    const float row_max = s_max[0];
    const float inv = 1.0f / s_sum[0];
#else
    __local float scratch[LOCAL_SIZE];
    float m = LOWEST;
    for (unsigned int j = lid; j < cols; j += LOCAL_SIZE) m = row[j] > m ? row[j] : m;
    const float row_max = group_max(scratch, m);
    float s = 0.0f;
    for (unsigned int j = lid; j < cols; j += LOCAL_SIZE) s += exp(row[j] - row_max);
    const float inv = 1.0f / group_sum(scratch, s);
#endif
    for (unsigned int j = lid; j < cols; j += LOCAL_SIZE) y[base + j] = exp(row[j] - row_max) * inv;
}

#else  // a work-item per row
__kernel __attribute__((reqd_work_group_size(LOCAL_SIZE, 1, 1)))
void softmax(const __global float* x, __global float* y, const unsigned int rows, const unsigned int cols) {
    const size_t r = get_global_id(0);
    if (r >= rows) return;
    const size_t base = r * cols;
    const __global float* row = x + base;
#if ONLINE
    float row_max = LOWEST, d = 0.0f;
    for (unsigned int j = 0; j < cols; ++j) ONLINE_STEP(row_max, d, row[j]);
    const float inv = 1.0f / d;
#else
    float row_max = LOWEST;
    for (unsigned int j = 0; j < cols; ++j) row_max = row[j] > row_max ? row[j] : row_max;
    float s = 0.0f;
    for (unsigned int j = 0; j < cols; ++j) s += exp(row[j] - row_max);
    const float inv = 1.0f / s;
#endif
    for (unsigned int j = 0; j < cols; ++j) y[base + j] = exp(row[j] - row_max) * inv;
}
#endif
