// General 2-D convolution (correlation, no mask flip) of a float32 image with a K x K mask,
// clamp-to-edge. Injected (-D): RADIUS (K = 2 RADIUS + 1), GROUP_X, GROUP_Y, MASK_MODE (0 __constant,
// 1 __global, 2 compile-time MASK_LIST), MASK_LIST (mode 2 only: K*K floats, row-major).
// Images are row-major float32, width x height. Every kernel adds the taps in the same order
// (rows j, then columns i, one accumulator), so the variants differ only in where taps come from.

#define K (2 * RADIUS + 1)
#define TAPS (K * K)

#if MASK_MODE == 0
#define MASK_PARAM __constant float* mask
#define MASK(j, i) mask[(j) * K + (i)]
#elif MASK_MODE == 1
#define MASK_PARAM const __global float* mask
#define MASK(j, i) mask[(j) * K + (i)]
#else
#define MASK_PARAM const __global float* unused_mask
#ifdef MASK_LIST
__constant float compiled_mask[TAPS] = {MASK_LIST};
#define MASK(j, i) compiled_mask[(j) * K + (i)]
#endif
#endif

inline int clamp_index(int i, int n) { return clamp(i, 0, n - 1); }

// direct: K x K taps straight from global memory.
__kernel __attribute__((reqd_work_group_size(GROUP_X, GROUP_Y, 1)))
void conv2d_direct(const __global float* src, __global float* dst, MASK_PARAM,
                   const int width, const int height) {
    const int x = get_global_id(0), y = get_global_id(1);
    if (x >= width || y >= height) return;
    float total = 0.0f;
    if (x >= RADIUS && x + RADIUS < width && y >= RADIUS && y + RADIUS < height) {
        // interior: no clamping, so CPU compilers vectorise; same taps, same order
        const __global float* corner = src + (y - RADIUS) * width + (x - RADIUS);
        for (int j = 0; j < K; ++j)
            for (int i = 0; i < K; ++i) total += MASK(j, i) * corner[j * width + i];
    } else {
        for (int j = 0; j < K; ++j) {
            const __global float* row = src + clamp_index(y + j - RADIUS, height) * width;
            for (int i = 0; i < K; ++i) total += MASK(j, i) * row[clamp_index(x + i - RADIUS, width)];
        }
    }
    dst[y * width + x] = total;
}

// local-tile: the group stages its tile plus a RADIUS apron on all four sides (clamped at the
// image edge, so the taps never clamp), then every work-item reads its K x K taps from there.
// Every work-item loads before the barrier, idle edge ones included.
#define TILE_W (GROUP_X + 2 * RADIUS)
#define TILE_H (GROUP_Y + 2 * RADIUS)

__kernel __attribute__((reqd_work_group_size(GROUP_X, GROUP_Y, 1)))
void conv2d_local(const __global float* src, __global float* dst, MASK_PARAM,
                  const int width, const int height) {
    __local float tile[TILE_H][TILE_W];
    const int lx = get_local_id(0), ly = get_local_id(1);
    const int x0 = get_group_id(0) * GROUP_X - RADIUS, y0 = get_group_id(1) * GROUP_Y - RADIUS;
    for (int j = ly; j < TILE_H; j += GROUP_Y) {
        const __global float* row = src + clamp_index(y0 + j, height) * width;
        for (int i = lx; i < TILE_W; i += GROUP_X) tile[j][i] = row[clamp_index(x0 + i, width)];
    }
    barrier(CLK_LOCAL_MEM_FENCE);
    const int x = get_global_id(0), y = get_global_id(1);
    if (x >= width || y >= height) return;
    float total = 0.0f;
    for (int j = 0; j < K; ++j)
        for (int i = 0; i < K; ++i) total += MASK(j, i) * tile[ly + j][lx + i];
    dst[y * width + x] = total;
}

// image: taps through the texture unit; the sampler clamps out-of-range pixel coordinates to
// the edge (CLK_ADDRESS_CLAMP_TO_EDGE), so the kernel passes them unclamped.
__constant sampler_t clamp_nearest = CLK_NORMALIZED_COORDS_FALSE | CLK_ADDRESS_CLAMP_TO_EDGE |
                                     CLK_FILTER_NEAREST;

__kernel __attribute__((reqd_work_group_size(GROUP_X, GROUP_Y, 1)))
void conv2d_image(__read_only image2d_t src, __global float* dst, MASK_PARAM,
                  const int width, const int height) {
    const int x = get_global_id(0), y = get_global_id(1);
    if (x >= width || y >= height) return;
    float total = 0.0f;
    for (int j = 0; j < K; ++j)
        for (int i = 0; i < K; ++i)
            total += MASK(j, i) * read_imagef(src, clamp_nearest, (int2)(x + i - RADIUS, y + j - RADIUS)).x;
    dst[y * width + x] = total;
}
