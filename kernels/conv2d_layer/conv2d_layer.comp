#version 430
// CNN convolution layer: the GLSL twin of conv2d_layer.cl (read it for the defines, the GEMM view
// and the tap orders). Entries by CONV_KERNEL: 0 direct, 1 im2col, 2 gemm's tiled kernel
// (gemm/gemm_core.comp, included below with this layer's hooks).
// Uniforms: group_count (the host folds the work-groups into a 2-D dispatch), groups_x and
// groups_y (direct: work-groups along x and y; im2col: groups_x along the taps), M (pixels).
// Bindings (direct, im2col): 0 the input image, 1 weights (direct) or the im2col buffer, 2 bias, 3 out.
// llvmpipe runs invocations as SIMD lanes and loads even where a guard is false: every index
// into the image is clamped before the select that zeroes the padding.

#define TAPS (CONV_C * KS * KS)
#if LAYOUT_NHWC
#define IN_INDEX(i, c, y, x) ((((i) * CONV_H + (y)) * CONV_W + (x)) * CONV_C + (c))
#define OUT_AT(i, k, y, x) ((((i) * CONV_H + (y)) * CONV_W + (x)) * CONV_K + (k))
#define TAP_C(j) ((j) % CONV_C)
#define TAP_R(j) ((j) / CONV_C / KS)
#define TAP_S(j) ((j) / CONV_C % KS)
#else
#define IN_INDEX(i, c, y, x) ((((i) * CONV_C + (c)) * CONV_H + (y)) * CONV_W + (x))
#define OUT_AT(i, k, y, x) ((((i) * CONV_K + (k)) * CONV_H + (y)) * CONV_W + (x))
#define TAP_C(j) ((j) / (KS * KS))
#define TAP_R(j) ((j) % (KS * KS) / KS)
#define TAP_S(j) ((j) % KS)
#endif

float act(float v) {
#if ACTIVATION == 1
    return max(v, 0.0);
#else
    return v;
#endif
}

// The image value under tap j of pixel m (zero in the padding), the im2col matrix's (m, j).
#define GATHER_BODY(src)                                                                    \
    int i = int(m) / PLANE, p = int(m) % PLANE;                                             \
    int sy = p / CONV_W + TAP_R(int(j)) - PAD, sx = p % CONV_W + TAP_S(int(j)) - PAD;       \
    bool inside = uint(sy) < uint(CONV_H) && uint(sx) < uint(CONV_W);                       \
    float v = src[IN_INDEX(i, TAP_C(int(j)), clamp(sy, 0, CONV_H - 1), clamp(sx, 0, CONV_W - 1))]; \
    return inside ? v : 0.0;

#if CONV_KERNEL < 2  // gemm_core.comp has its own
uint flat_group() { return gl_WorkGroupID.y * gl_NumWorkGroups.x + gl_WorkGroupID.x; }
#endif

#if CONV_KERNEL == 0
layout(local_size_x = GX, local_size_y = GY) in;
uniform uint group_count;
uniform uint groups_x;
uniform uint groups_y;
layout(std430, binding = 0) readonly buffer Ib { float image[]; };
layout(std430, binding = 1) readonly buffer Wb { float w[]; };
layout(std430, binding = 2) readonly buffer Bb { float b[]; };
layout(std430, binding = 3) writeonly buffer Ob { float outv[]; };

// direct: PER_ITEM filters of one pixel per invocation (filters past K read filter K - 1's weights,
// never stored); the taps in the layout's order, the channels of a pixel innermost for nhwc.
void main() {
    uint group = flat_group();
    if (group >= group_count) return;
    int x = int((group % groups_x) * uint(GX) + gl_LocalInvocationID.x);
    int y = int((group / groups_x % groups_y) * uint(GY) + gl_LocalInvocationID.y);
    int z = int(group / (groups_x * groups_y));
    if (x >= CONV_W || y >= CONV_H) return;
    int i = z / FILTER_BLOCKS, f0 = (z % FILTER_BLOCKS) * PER_ITEM;
    int wf[PER_ITEM];
    float acc[PER_ITEM];
    for (int f = 0; f < PER_ITEM; ++f) {
        wf[f] = min(f0 + f, CONV_K - 1) * TAPS;
        acc[f] = 0.0;
    }
#if LAYOUT_NHWC
    for (int r = 0; r < KS; ++r) {
        int sy = y + r - PAD;
        if (uint(sy) >= uint(CONV_H)) continue;
        for (int s = 0; s < KS; ++s) {
            int sx = x + s - PAD;
            if (uint(sx) >= uint(CONV_W)) continue;
            int src = IN_INDEX(i, 0, sy, sx), j0 = (r * KS + s) * CONV_C;
            for (int c = 0; c < CONV_C; ++c) {
                float v = image[src + c];
                for (int f = 0; f < PER_ITEM; ++f) acc[f] += v * w[wf[f] + j0 + c];
            }
        }
    }
#else
    for (int c = 0; c < CONV_C; ++c) {
        int plane = IN_INDEX(i, c, 0, 0);
        for (int r = 0; r < KS; ++r) {
            int sy = y + r - PAD;
            if (uint(sy) >= uint(CONV_H)) continue;
            for (int s = 0; s < KS; ++s) {
                int sx = x + s - PAD;
                if (uint(sx) >= uint(CONV_W)) continue;
                float v = image[plane + sy * CONV_W + sx];
                int j = (c * KS + r) * KS + s;
                for (int f = 0; f < PER_ITEM; ++f) acc[f] += v * w[wf[f] + j];
            }
        }
    }
#endif
    for (int f = 0; f < PER_ITEM; ++f) {
        int k = f0 + f;
        if (k < CONV_K) outv[OUT_AT(i, k, y, x)] = act(acc[f] + b[k]);
    }
}

#elif CONV_KERNEL == 1
layout(local_size_x = GX) in;
uniform uint group_count;
uniform uint groups_x;
uniform uint M;
layout(std430, binding = 0) readonly buffer Ib { float image[]; };
layout(std430, binding = 1) writeonly buffer Cb { float cols[]; };

float gather(uint m, uint j) { GATHER_BODY(image) }

// im2col: cols[m, j] for every pixel m and tap j; neighbouring invocations on neighbouring taps.
void main() {
    uint group = flat_group();
    if (group >= group_count) return;
    uint j = (group % groups_x) * uint(GX) + gl_LocalInvocationID.x, m = group / groups_x;
    if (j < uint(TAPS) && m < M) cols[m * uint(TAPS) + j] = gather(m, j);
}

#else
// gemm's tiled kernel on the GEMM view; out stored where the layout puts pixel m of filter n.
#if !LAYOUT_NHWC
#define OUT_INDEX(m, n) ((((m) / uint(PLANE)) * N + (n)) * uint(PLANE) + (m) % uint(PLANE))
#endif
#if IMPLICIT
float gather_x(uint m, uint j);  // defined below, after gemm's buffer X (the image here) is declared
#define X_AT(row, k) gather_x(row, k)
#endif
#include "gemm/gemm_core.comp"
#if IMPLICIT
float gather_x(uint m, uint j) { GATHER_BODY(X) }
#endif
#endif
