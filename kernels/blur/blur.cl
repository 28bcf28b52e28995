// Separable Gaussian blur, clamp-to-edge. Injected (-D): RADIUS, GROUP_X, GROUP_Y,
// WEIGHTS_MODE (0 __constant, 1 __global, 2 compile-time WEIGHT_LIST), WEIGHT_LIST (mode 2 only).
// Images are row-major float32, width x height; indices are clamped, never read out of range.

#define TAPS (2 * RADIUS + 1)

#if WEIGHTS_MODE == 0
#define WEIGHTS_PARAM __constant float* weights
#define WEIGHT(k) weights[(k)]
#elif WEIGHTS_MODE == 1
#define WEIGHTS_PARAM const __global float* weights
#define WEIGHT(k) weights[(k)]
#else
#define WEIGHTS_PARAM const __global float* unused_weights
#ifdef WEIGHT_LIST
__constant float compiled_weights[TAPS] = {WEIGHT_LIST};
#define WEIGHT(k) compiled_weights[(k)]
#endif
#endif

inline int clamp_index(int i, int n) { return clamp(i, 0, n - 1); }

// direct-2d: every output reads (2r+1)^2 taps of the input, weights as an outer product.
__kernel __attribute__((reqd_work_group_size(GROUP_X, GROUP_Y, 1)))
void blur_direct(const __global float* src, __global float* dst, WEIGHTS_PARAM,
                 const int width, const int height) {
    const int x = get_global_id(0), y = get_global_id(1);
    if (x >= width || y >= height) return;
    float total = 0.0f;
    for (int j = 0; j < TAPS; ++j) {
        const int yy = clamp_index(y + j - RADIUS, height);
        float row = 0.0f;
        for (int i = 0; i < TAPS; ++i)
            row += WEIGHT(i) * src[yy * width + clamp_index(x + i - RADIUS, width)];
        total += WEIGHT(j) * row;
    }
    dst[y * width + x] = total;
}

// separable-global: row pass, then column pass, each straight from global memory.
__kernel __attribute__((reqd_work_group_size(GROUP_X, GROUP_Y, 1)))
void blur_rows(const __global float* src, __global float* dst, WEIGHTS_PARAM,
               const int width, const int height) {
    const int x = get_global_id(0), y = get_global_id(1);
    if (x >= width || y >= height) return;
    const __global float* row = src + y * width;
    float total = 0.0f;
    if (x >= RADIUS && x + RADIUS < width) {  // interior: no clamping, so CPUs vectorise (3x on PoCL)
        for (int i = 0; i < TAPS; ++i) total += WEIGHT(i) * row[x + i - RADIUS];
    } else {
        for (int i = 0; i < TAPS; ++i) total += WEIGHT(i) * row[clamp_index(x + i - RADIUS, width)];
    }
    dst[y * width + x] = total;
}

__kernel __attribute__((reqd_work_group_size(GROUP_X, GROUP_Y, 1)))
void blur_columns(const __global float* src, __global float* dst, WEIGHTS_PARAM,
                  const int width, const int height) {
    const int x = get_global_id(0), y = get_global_id(1);
    if (x >= width || y >= height) return;
    float total = 0.0f;
    if (y >= RADIUS && y + RADIUS < height) {  // interior: the same taps, same order, unclamped
        for (int j = 0; j < TAPS; ++j) total += WEIGHT(j) * src[(y + j - RADIUS) * width + x];
    } else {
        for (int j = 0; j < TAPS; ++j) total += WEIGHT(j) * src[clamp_index(y + j - RADIUS, height) * width + x];
    }
    dst[y * width + x] = total;
}

// separable-local: each pass stages a tile plus its apron (clamped) in local memory first.
__kernel __attribute__((reqd_work_group_size(GROUP_X, GROUP_Y, 1)))
void blur_rows_local(const __global float* src, __global float* dst, WEIGHTS_PARAM,
                     const int width, const int height) {
    __local float tile[GROUP_Y][GROUP_X + 2 * RADIUS];
    const int lx = get_local_id(0), ly = get_local_id(1);
    const int x0 = get_group_id(0) * GROUP_X - RADIUS;
    const int y = min((int)get_global_id(1), height - 1);
    for (int i = lx; i < GROUP_X + 2 * RADIUS; i += GROUP_X)
        tile[ly][i] = src[y * width + clamp_index(x0 + i, width)];
    barrier(CLK_LOCAL_MEM_FENCE);
    const int x = get_global_id(0);
    if (x >= width || get_global_id(1) >= (size_t)height) return;
    float total = 0.0f;
    for (int i = 0; i < TAPS; ++i) total += WEIGHT(i) * tile[ly][lx + i];
    dst[y * width + x] = total;
}

__kernel __attribute__((reqd_work_group_size(GROUP_X, GROUP_Y, 1)))
void blur_columns_local(const __global float* src, __global float* dst, WEIGHTS_PARAM,
                        const int width, const int height) {
    __local float tile[GROUP_Y + 2 * RADIUS][GROUP_X];
    const int lx = get_local_id(0), ly = get_local_id(1);
    const int y0 = get_group_id(1) * GROUP_Y - RADIUS;
    const int x = min((int)get_global_id(0), width - 1);
    for (int j = ly; j < GROUP_Y + 2 * RADIUS; j += GROUP_Y)
        tile[j][lx] = src[clamp_index(y0 + j, height) * width + x];
    barrier(CLK_LOCAL_MEM_FENCE);
    const int y = get_global_id(1);
    if (get_global_id(0) >= (size_t)width || y >= height) return;
    float total = 0.0f;
    for (int j = 0; j < TAPS; ++j) total += WEIGHT(j) * tile[ly + j][lx];
    dst[y * width + x] = total;
}

// image: both passes sample through the texture unit, clamp-to-edge, nearest, pixel coordinates.
__constant sampler_t clamp_nearest = CLK_NORMALIZED_COORDS_FALSE | CLK_ADDRESS_CLAMP_TO_EDGE |
                                     CLK_FILTER_NEAREST;

__kernel __attribute__((reqd_work_group_size(GROUP_X, GROUP_Y, 1)))
void blur_rows_image(__read_only image2d_t src, __write_only image2d_t dst, WEIGHTS_PARAM,
                     const int width, const int height) {
    const int x = get_global_id(0), y = get_global_id(1);
    if (x >= width || y >= height) return;
    float total = 0.0f;
    for (int i = 0; i < TAPS; ++i)
        total += WEIGHT(i) * read_imagef(src, clamp_nearest, (int2)(x + i - RADIUS, y)).x;
    write_imagef(dst, (int2)(x, y), (float4)(total, 0.0f, 0.0f, 1.0f));
}

__kernel __attribute__((reqd_work_group_size(GROUP_X, GROUP_Y, 1)))
void blur_columns_image(__read_only image2d_t src, __global float* dst, WEIGHTS_PARAM,
                        const int width, const int height) {
    const int x = get_global_id(0), y = get_global_id(1);
    if (x >= width || y >= height) return;
    float total = 0.0f;
    for (int j = 0; j < TAPS; ++j)
        total += WEIGHT(j) * read_imagef(src, clamp_nearest, (int2)(x, y + j - RADIUS)).x;
    dst[y * width + x] = total;
}

// linear-sampling: pairs of taps merged into one bilinear fetch at a fractional offset (Rakos):
// MERGED taps of (offset, weight), offsets relative to the output pixel, symmetric about 0.
// GPUs filter with 8-bit fractions, so this variant carries a looser tolerance (~1e-3).
#if WEIGHTS_MODE == 0
#define TAPS_PARAM __constant float2* merged
#define MERGED_TAP(k) merged[(k)]
#elif WEIGHTS_MODE == 1
#define TAPS_PARAM const __global float2* merged
#define MERGED_TAP(k) merged[(k)]
#else
#define TAPS_PARAM const __global float2* unused_merged
#ifdef MERGED_LIST
__constant float2 compiled_merged[MERGED] = {MERGED_LIST};
#define MERGED_TAP(k) compiled_merged[(k)]
#endif
#endif

#ifdef MERGED
__constant sampler_t clamp_linear = CLK_NORMALIZED_COORDS_FALSE | CLK_ADDRESS_CLAMP_TO_EDGE |
                                    CLK_FILTER_LINEAR;

__kernel __attribute__((reqd_work_group_size(GROUP_X, GROUP_Y, 1)))
void blur_rows_linear(__read_only image2d_t src, __write_only image2d_t dst, TAPS_PARAM,
                      const int width, const int height) {
    const int x = get_global_id(0), y = get_global_id(1);
    if (x >= width || y >= height) return;
    float total = 0.0f;
    for (int k = 0; k < MERGED; ++k) {
        const float2 tap = MERGED_TAP(k);
        total += tap.y * read_imagef(src, clamp_linear, (float2)(x + 0.5f + tap.x, y + 0.5f)).x;
    }
    write_imagef(dst, (int2)(x, y), (float4)(total, 0.0f, 0.0f, 1.0f));
}

__kernel __attribute__((reqd_work_group_size(GROUP_X, GROUP_Y, 1)))
void blur_columns_linear(__read_only image2d_t src, __global float* dst, TAPS_PARAM,
                         const int width, const int height) {
    const int x = get_global_id(0), y = get_global_id(1);
    if (x >= width || y >= height) return;
    float total = 0.0f;
    for (int k = 0; k < MERGED; ++k) {
        const float2 tap = MERGED_TAP(k);
        total += tap.y * read_imagef(src, clamp_linear, (float2)(x + 0.5f, y + 0.5f + tap.x)).x;
    }
    dst[y * width + x] = total;
}
#endif

// fused-local: one kernel, both passes through local memory. The group stages its tile plus a
// RADIUS apron on all four sides, blurs the rows of the whole (GROUP_Y + 2R)-row band into a
// second local array, then blurs its columns: no intermediate image in global memory.
#define FUSED_W (GROUP_X + 2 * RADIUS)
#define FUSED_H (GROUP_Y + 2 * RADIUS)

__kernel __attribute__((reqd_work_group_size(GROUP_X, GROUP_Y, 1)))
void blur_fused_local(const __global float* src, __global float* dst, WEIGHTS_PARAM,
                      const int width, const int height) {
    __local float tile[FUSED_H][FUSED_W];
    __local float rows[FUSED_H][GROUP_X];
    const int lx = get_local_id(0), ly = get_local_id(1);
    const int x0 = get_group_id(0) * GROUP_X - RADIUS, y0 = get_group_id(1) * GROUP_Y - RADIUS;
    for (int j = ly; j < FUSED_H; j += GROUP_Y)
        for (int i = lx; i < FUSED_W; i += GROUP_X)
            tile[j][i] = src[clamp_index(y0 + j, height) * width + clamp_index(x0 + i, width)];
    barrier(CLK_LOCAL_MEM_FENCE);
    for (int j = ly; j < FUSED_H; j += GROUP_Y) {
        float total = 0.0f;
        for (int i = 0; i < TAPS; ++i) total += WEIGHT(i) * tile[j][lx + i];
        rows[j][lx] = total;
    }
    barrier(CLK_LOCAL_MEM_FENCE);
    const int x = get_global_id(0), y = get_global_id(1);
    if (x >= width || y >= height) return;
    float total = 0.0f;
    for (int j = 0; j < TAPS; ++j) total += WEIGHT(j) * rows[ly + j][lx];
    dst[y * width + x] = total;
}
