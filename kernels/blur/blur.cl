// Separable Gaussian blur, clamp-to-edge. Injected (-D): RADIUS, GROUP_X, GROUP_Y,
// WEIGHTS_MODE (0 __constant, 1 __global, 2 compile-time WEIGHT_LIST), WEIGHT_LIST (mode 2 only),
// CHANNELS (1: r32f, 4: interleaved RGBA), STORAGE_U8 (1: RGBA stored as uchar4), ITEMS (output
// pixels per work-item along x), LANES (CHANNELS * ITEMS: 1, 2, 4, 8 or 16).
// Images are row-major, width x height pixels; indices are clamped, never read out of range.
// The stored image is read and written in its storage type; every intermediate (the row pass's
// output, local tiles) is float, so uint8 is rounded once, at the final store (round to nearest
// even, saturated).

#define TAPS (2 * RADIUS + 1)
#ifndef CHANNELS
#define CHANNELS 1
#endif
#ifndef STORAGE_U8
#define STORAGE_U8 0
#endif
#ifndef ITEMS
#define ITEMS 1
#endif
#ifndef LANES
#define LANES 1  /* CHANNELS * ITEMS, injected as one literal so it pastes into float##LANES */
#endif
#define CAT(a, b) a##b
#define XCAT(a, b) CAT(a, b)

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
#if WEIGHTS_MODE == 2
#define WEIGHTS_ARG unused_weights  /* the weights parameter's name, to pass it on to helpers */
#else
#define WEIGHTS_ARG weights
#endif

// One pixel's channels as float (pixel_t) and its float / stored access by pixel index.
#if CHANNELS == 1
typedef float pixel_t;
#define MID_LOAD(p, i) ((p)[(i)])
#define MID_STORE(p, i, v) ((p)[(i)] = (v))
#define AS_FLOAT4(v) ((float4)((v), 0.0f, 0.0f, 1.0f))
#define FROM_FLOAT4(v) ((v).x)
#else
typedef float4 pixel_t;
#define MID_LOAD(p, i) vload4((i), (p))
#define MID_STORE(p, i, v) vstore4((v), (i), (p))
#define AS_FLOAT4(v) (v)
#define FROM_FLOAT4(v) (v)
#endif
#if STORAGE_U8
typedef uchar stored_t;
#define PIX_LOAD(p, i) convert_float4(vload4((i), (p)))
#define PIX_STORE(p, i, v) vstore4(convert_uchar4_sat_rte(v), (i), (p))
#define IMAGE_SCALE 255.0f  /* UNORM_INT8 images read as value / 255 */
#else
typedef float stored_t;
#define PIX_LOAD(p, i) MID_LOAD(p, i)
#define PIX_STORE(p, i, v) MID_STORE(p, i, v)
#define IMAGE_SCALE 1.0f
#endif

// ITEMS neighbouring pixels as one vector of LANES floats: the interior path of a work-item,
// loaded and stored at any element offset (vloadn(0, p + offset)), so CPUs get explicit SIMD.
#if LANES > 1
typedef XCAT(float, LANES) lanes_t;
#ifdef __clang__
// Clang-based compilers (PoCL): a vector type of 4-byte alignment loads in one unaligned SIMD
// instruction, where vloadn may be assembled lane by lane (1.3x on PoCL's sliding-private).
typedef float unaligned_lanes_t __attribute__((ext_vector_type(LANES), aligned(4)));
#define VLOAD_MID(p) (*(const __global unaligned_lanes_t*)(p))
#else
#define VLOAD_MID(p) XCAT(vload, LANES)(0, (p))
#endif
#define VSTORE_MID(v, p) XCAT(vstore, LANES)((v), 0, (p))
#define VLOAD_PRIVATE(p) XCAT(vload, LANES)(0, (p))
#else
typedef float lanes_t;
#define VLOAD_MID(p) (*(p))
#define VSTORE_MID(v, p) (*(p) = (v))
#define VLOAD_PRIVATE(p) (*(p))
#endif
#if STORAGE_U8
#define VLOAD_STORED(p) XCAT(convert_float, LANES)(XCAT(vload, LANES)(0, (p)))
#define VSTORE_STORED(v, p) XCAT(vstore, LANES)(XCAT(XCAT(convert_uchar, LANES), _sat_rte)(v), 0, (p))
#else
#define VLOAD_STORED(p) VLOAD_MID(p)
#define VSTORE_STORED(v, p) VSTORE_MID(v, p)
#endif

inline int clamp_index(int i, int n) { return clamp(i, 0, n - 1); }

// Whether the ITEMS outputs from x0 read only in-range columns (the unclamped vector path).
inline bool row_interior(int x0, int width) { return x0 >= RADIUS && x0 + ITEMS - 1 + RADIUS < width; }

// direct-2d: every output reads (2r+1)^2 taps of the input, weights as an outer product.
__kernel __attribute__((reqd_work_group_size(GROUP_X, GROUP_Y, 1)))
void blur_direct(const __global stored_t* src, __global stored_t* dst, WEIGHTS_PARAM,
                 const int width, const int height) {
    const int x0 = get_global_id(0) * ITEMS, y = get_global_id(1);
    if (x0 >= width || y >= height) return;
    if (row_interior(x0, width)) {
        lanes_t total = (lanes_t)(0.0f);
        for (int j = 0; j < TAPS; ++j) {
            const __global stored_t* line = src + (size_t)clamp_index(y + j - RADIUS, height) * width * CHANNELS;
            lanes_t row = (lanes_t)(0.0f);
            for (int i = 0; i < TAPS; ++i) row += WEIGHT(i) * VLOAD_STORED(line + (x0 + i - RADIUS) * CHANNELS);
            total += WEIGHT(j) * row;
        }
        VSTORE_STORED(total, dst + ((size_t)y * width + x0) * CHANNELS);
        return;
    }
    for (int x = x0; x < min(x0 + ITEMS, width); ++x) {
        pixel_t total = (pixel_t)(0.0f);
        for (int j = 0; j < TAPS; ++j) {
            const __global stored_t* line = src + (size_t)clamp_index(y + j - RADIUS, height) * width * CHANNELS;
            pixel_t row = (pixel_t)(0.0f);
            for (int i = 0; i < TAPS; ++i) row += WEIGHT(i) * PIX_LOAD(line, clamp_index(x + i - RADIUS, width));
            total += WEIGHT(j) * row;
        }
        PIX_STORE(dst, (size_t)y * width + x, total);
    }
}

// separable-global: row pass, then column pass, each straight from global memory; the float
// intermediate image between them.
__kernel __attribute__((reqd_work_group_size(GROUP_X, GROUP_Y, 1)))
void blur_rows(const __global stored_t* src, __global float* dst, WEIGHTS_PARAM,
               const int width, const int height) {
    const int x0 = get_global_id(0) * ITEMS, y = get_global_id(1);
    if (x0 >= width || y >= height) return;
    const __global stored_t* row = src + (size_t)y * width * CHANNELS;
    __global float* out = dst + (size_t)y * width * CHANNELS;
    if (row_interior(x0, width)) {  // interior: no clamping, so CPUs vectorise (3x on PoCL)
        lanes_t total = (lanes_t)(0.0f);
        for (int i = 0; i < TAPS; ++i) total += WEIGHT(i) * VLOAD_STORED(row + (x0 + i - RADIUS) * CHANNELS);
        VSTORE_MID(total, out + x0 * CHANNELS);
        return;
    }
    for (int x = x0; x < min(x0 + ITEMS, width); ++x) {
        pixel_t total = (pixel_t)(0.0f);
        for (int i = 0; i < TAPS; ++i) total += WEIGHT(i) * PIX_LOAD(row, clamp_index(x + i - RADIUS, width));
        MID_STORE(out, x, total);
    }
}

__kernel __attribute__((reqd_work_group_size(GROUP_X, GROUP_Y, 1)))
void blur_columns(const __global float* src, __global stored_t* dst, WEIGHTS_PARAM,
                  const int width, const int height) {
    const int x0 = get_global_id(0) * ITEMS, y = get_global_id(1);
    if (x0 >= width || y >= height) return;
    if (x0 + ITEMS <= width) {  // whole vector in range; only the row index is clamped
        lanes_t total = (lanes_t)(0.0f);
        for (int j = 0; j < TAPS; ++j)
            total += WEIGHT(j) * VLOAD_MID(src + ((size_t)clamp_index(y + j - RADIUS, height) * width + x0) * CHANNELS);
        VSTORE_STORED(total, dst + ((size_t)y * width + x0) * CHANNELS);
        return;
    }
    for (int x = x0; x < width; ++x) {
        pixel_t total = (pixel_t)(0.0f);
        for (int j = 0; j < TAPS; ++j)
            total += WEIGHT(j) * MID_LOAD(src, (size_t)clamp_index(y + j - RADIUS, height) * width + x);
        PIX_STORE(dst, (size_t)y * width + x, total);
    }
}

// separable-local: each pass stages a tile plus its apron (clamped) in local memory first
// (one pixel per work-item).
__kernel __attribute__((reqd_work_group_size(GROUP_X, GROUP_Y, 1)))
void blur_rows_local(const __global stored_t* src, __global float* dst, WEIGHTS_PARAM,
                     const int width, const int height) {
    __local pixel_t tile[GROUP_Y][GROUP_X + 2 * RADIUS];
    const int lx = get_local_id(0), ly = get_local_id(1);
    const int x0 = get_group_id(0) * GROUP_X - RADIUS;
    const int y = min((int)get_global_id(1), height - 1);
    for (int i = lx; i < GROUP_X + 2 * RADIUS; i += GROUP_X)
        tile[ly][i] = PIX_LOAD(src, (size_t)y * width + clamp_index(x0 + i, width));
    barrier(CLK_LOCAL_MEM_FENCE);
    const int x = get_global_id(0);
    if (x >= width || get_global_id(1) >= (size_t)height) return;
    pixel_t total = (pixel_t)(0.0f);
    for (int i = 0; i < TAPS; ++i) total += WEIGHT(i) * tile[ly][lx + i];
    MID_STORE(dst, (size_t)y * width + x, total);
}

__kernel __attribute__((reqd_work_group_size(GROUP_X, GROUP_Y, 1)))
void blur_columns_local(const __global float* src, __global stored_t* dst, WEIGHTS_PARAM,
                        const int width, const int height) {
    __local pixel_t tile[GROUP_Y + 2 * RADIUS][GROUP_X];
    const int lx = get_local_id(0), ly = get_local_id(1);
    const int y0 = get_group_id(1) * GROUP_Y - RADIUS;
    const int x = min((int)get_global_id(0), width - 1);
    for (int j = ly; j < GROUP_Y + 2 * RADIUS; j += GROUP_Y)
        tile[j][lx] = MID_LOAD(src, (size_t)clamp_index(y0 + j, height) * width + x);
    barrier(CLK_LOCAL_MEM_FENCE);
    const int y = get_global_id(1);
    if (get_global_id(0) >= (size_t)width || y >= height) return;
    pixel_t total = (pixel_t)(0.0f);
    for (int j = 0; j < TAPS; ++j) total += WEIGHT(j) * tile[ly + j][lx];
    PIX_STORE(dst, (size_t)y * width + x, total);
}

// image: both passes sample through the texture unit, clamp-to-edge, nearest, pixel coordinates.
// The row pass writes a float image (CL_R or CL_RGBA, CL_FLOAT); the column pass the stored buffer.
__constant sampler_t clamp_nearest = CLK_NORMALIZED_COORDS_FALSE | CLK_ADDRESS_CLAMP_TO_EDGE |
                                     CLK_FILTER_NEAREST;

__kernel __attribute__((reqd_work_group_size(GROUP_X, GROUP_Y, 1)))
void blur_rows_image(__read_only image2d_t src, __write_only image2d_t dst, WEIGHTS_PARAM,
                     const int width, const int height) {
    const int x = get_global_id(0), y = get_global_id(1);
    if (x >= width || y >= height) return;
    pixel_t total = (pixel_t)(0.0f);
    for (int i = 0; i < TAPS; ++i)
        total += WEIGHT(i) * FROM_FLOAT4(read_imagef(src, clamp_nearest, (int2)(x + i - RADIUS, y)));
    write_imagef(dst, (int2)(x, y), AS_FLOAT4(total));
}

__kernel __attribute__((reqd_work_group_size(GROUP_X, GROUP_Y, 1)))
void blur_columns_image(__read_only image2d_t src, __global stored_t* dst, WEIGHTS_PARAM,
                        const int width, const int height) {
    const int x = get_global_id(0), y = get_global_id(1);
    if (x >= width || y >= height) return;
    pixel_t total = (pixel_t)(0.0f);
    for (int j = 0; j < TAPS; ++j)
        total += WEIGHT(j) * FROM_FLOAT4(read_imagef(src, clamp_nearest, (int2)(x, y + j - RADIUS)));
    PIX_STORE(dst, (size_t)y * width + x, total * IMAGE_SCALE);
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
    pixel_t total = (pixel_t)(0.0f);
    for (int k = 0; k < MERGED; ++k) {
        const float2 tap = MERGED_TAP(k);
        total += tap.y * FROM_FLOAT4(read_imagef(src, clamp_linear, (float2)(x + 0.5f + tap.x, y + 0.5f)));
    }
    write_imagef(dst, (int2)(x, y), AS_FLOAT4(total));
}

__kernel __attribute__((reqd_work_group_size(GROUP_X, GROUP_Y, 1)))
void blur_columns_linear(__read_only image2d_t src, __global stored_t* dst, TAPS_PARAM,
                         const int width, const int height) {
    const int x = get_global_id(0), y = get_global_id(1);
    if (x >= width || y >= height) return;
    pixel_t total = (pixel_t)(0.0f);
    for (int k = 0; k < MERGED; ++k) {
        const float2 tap = MERGED_TAP(k);
        total += tap.y * FROM_FLOAT4(read_imagef(src, clamp_linear, (float2)(x + 0.5f, y + 0.5f + tap.x)));
    }
    PIX_STORE(dst, (size_t)y * width + x, total * IMAGE_SCALE);
}
#endif

// fused-local: one kernel, both passes through local memory. The group stages its tile plus a
// RADIUS apron on all four sides, blurs the rows of the whole (GROUP_Y + 2R)-row band into a
// second local array, then blurs its columns: no intermediate image in global memory.
#define FUSED_W (GROUP_X + 2 * RADIUS)
#define FUSED_H (GROUP_Y + 2 * RADIUS)

__kernel __attribute__((reqd_work_group_size(GROUP_X, GROUP_Y, 1)))
void blur_fused_local(const __global stored_t* src, __global stored_t* dst, WEIGHTS_PARAM,
                      const int width, const int height) {
    __local pixel_t tile[FUSED_H][FUSED_W];
    __local pixel_t rows[FUSED_H][GROUP_X];
    const int lx = get_local_id(0), ly = get_local_id(1);
    const int x0 = get_group_id(0) * GROUP_X - RADIUS, y0 = get_group_id(1) * GROUP_Y - RADIUS;
    for (int j = ly; j < FUSED_H; j += GROUP_Y)
        for (int i = lx; i < FUSED_W; i += GROUP_X)
            tile[j][i] = PIX_LOAD(src, (size_t)clamp_index(y0 + j, height) * width + clamp_index(x0 + i, width));
    barrier(CLK_LOCAL_MEM_FENCE);
    for (int j = ly; j < FUSED_H; j += GROUP_Y) {
        pixel_t total = (pixel_t)(0.0f);
        for (int i = 0; i < TAPS; ++i) total += WEIGHT(i) * tile[j][lx + i];
        rows[j][lx] = total;
    }
    barrier(CLK_LOCAL_MEM_FENCE);
    const int x = get_global_id(0), y = get_global_id(1);
    if (x >= width || y >= height) return;
    pixel_t total = (pixel_t)(0.0f);
    for (int j = 0; j < TAPS; ++j) total += WEIGHT(j) * rows[ly + j][lx];
    PIX_STORE(dst, (size_t)y * width + x, total);
}

// sliding-private: one kernel, no intermediate image and no local memory. Each work-item walks
// down a strip of STRIP_ROWS output rows for its ITEMS pixels, keeping the last TAPS row-blurred
// vectors in private memory (registers once the constant-count loops unroll): per output row it
// blurs one new input row and sums the TAPS it holds. The same taps in the same order as
// separable-global, so the results match it.
#ifdef STRIP_ROWS
// The row blur of input row yy at x0..x0+ITEMS-1 as one vector, unclamped in the interior: the
// ITEMS outputs share one load of their TAPS + ITEMS - 1 input pixels (row_loads=shared: ITEMS +
// 2r loads), or each tap is one vector load of ITEMS pixels (ROW_PER_TAP: ITEMS (2r + 1) pixels
// loaded, each vector at an offset a GPU cannot load as one wide access). Per pixel with clamped
// columns at the image's edges.
inline lanes_t row_blur(const __global stored_t* src, int yy, int x0, int width, WEIGHTS_PARAM) {
    const __global stored_t* row = src + (size_t)yy * width * CHANNELS;
    if (row_interior(x0, width)) {
#if ROW_PER_TAP
        lanes_t total = (lanes_t)(0.0f);
        #pragma unroll
        for (int i = 0; i < TAPS; ++i) total += WEIGHT(i) * VLOAD_STORED(row + (x0 + i - RADIUS) * CHANNELS);
        return total;
#else
        // each output sums its TAPS in separable-global's order, so the results are the same bits
        pixel_t window[TAPS + ITEMS - 1];
        #pragma unroll
        for (int i = 0; i < TAPS + ITEMS - 1; ++i) window[i] = PIX_LOAD(row, x0 + i - RADIUS);
        float shared_pixels[LANES];
        #pragma unroll
        for (int o = 0; o < ITEMS; ++o) {
            pixel_t sum = (pixel_t)(0.0f);
            #pragma unroll
            for (int i = 0; i < TAPS; ++i) sum += WEIGHT(i) * window[o + i];
            MID_STORE(shared_pixels, o, sum);
        }
        return VLOAD_PRIVATE(shared_pixels);
#endif
    }
    float pixels[LANES];
    for (int o = 0; o < ITEMS; ++o) {
        pixel_t sum = (pixel_t)(0.0f);
        for (int i = 0; i < TAPS; ++i) sum += WEIGHT(i) * PIX_LOAD(row, clamp_index(x0 + o + i - RADIUS, width));
        MID_STORE(pixels, o, sum);
    }
    return VLOAD_PRIVATE(pixels);
}

__kernel __attribute__((reqd_work_group_size(GROUP_X, GROUP_Y, 1)))
void blur_sliding_private(const __global stored_t* src, __global stored_t* dst, WEIGHTS_PARAM,
                          const int width, const int height) {
    const int x0 = get_global_id(0) * ITEMS, y0 = get_global_id(1) * STRIP_ROWS;
    if (x0 >= width || y0 >= height) return;
    lanes_t window[TAPS];  // window[j] = row blur of input row y - RADIUS + j
    // unrolled, so the window lives in registers and the shift is register renaming (1.3x on PoCL)
    #pragma unroll
    for (int j = 1; j < TAPS; ++j)
        window[j] = row_blur(src, clamp_index(y0 - RADIUS + j - 1, height), x0, width, WEIGHTS_ARG);
    const int y_end = min(y0 + STRIP_ROWS, height);
    for (int y = y0; y < y_end; ++y) {
        #pragma unroll
        for (int j = 0; j < TAPS - 1; ++j) window[j] = window[j + 1];
        window[TAPS - 1] = row_blur(src, clamp_index(y + RADIUS, height), x0, width, WEIGHTS_ARG);
        lanes_t total = (lanes_t)(0.0f);
        #pragma unroll
        for (int j = 0; j < TAPS; ++j) total += WEIGHT(j) * window[j];
        __global stored_t* out = dst + ((size_t)y * width + x0) * CHANNELS;
        if (x0 + ITEMS <= width) {
            VSTORE_STORED(total, out);
        } else {  // the strip's right edge hangs over the image: store the pixels inside it
            float pixels[LANES];
            VSTORE_MID(total, pixels);
            for (int o = 0; o < width - x0; ++o) PIX_STORE(out, o, MID_LOAD(pixels, o));
        }
    }
}
#endif
