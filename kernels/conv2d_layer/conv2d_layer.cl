// CNN convolution layer (stride 1, zero same padding, bias, optional ReLU): the OpenCL twin of
// conv2d_layer.comp and conv2d_layer_warp.py, on gpgpu/workloads/conv2d_layer/geometry.py.
//
// Defines: the shape CONV_C (channels), CONV_K (filters), CONV_H, CONV_W, KS (filter side), PAD
// (KS / 2), PLANE (H W); LAYOUT_NHWC (0: input and output (N, C, H, W); 1: (N, H, W, C)); ACTIVATION
// (0 none, 1 relu); CONV_KERNEL, the entry this program is: 0 conv_direct (GX x GY work-group over
// pixels, PER_ITEM filters per work-item, FILTER_BLOCKS = ceil(K / PER_ITEM)), 1 conv_im2col (GX
// work-items along the taps), 2 gemm's gemm_tiled on the layer's GEMM view with IMPLICIT (1: the
// input's slab gathered on the fly; 0: read from the im2col buffer) and gemm.cl's own defines.
//
// GEMM view: pixel m = (i H + y) W + x of the batch is a row, filter k a column, tap j a step of
// depth C KS KS. j runs (c, r, s) for nchw and (r, s, c) for nhwc; the host orders the weights the
// same way (weights matrix (K, C KS KS)). Everything is a macro: PoCL calls helpers out of line.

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

// the input under tap j of pixel m (zero in the padding): the im2col matrix's element (m, j)
#define PIX_Y(m) ((m) % PLANE / CONV_W)
#define PIX_X(m) ((m) % CONV_W)
#define SRC_Y(m, j) (PIX_Y(m) + TAP_R(j) - PAD)
#define SRC_X(m, j) (PIX_X(m) + TAP_S(j) - PAD)
#define INSIDE(y, x) ((uint)(y) < (uint)CONV_H && (uint)(x) < (uint)CONV_W)
#define GATHER(src, m, j) \
    (INSIDE(SRC_Y(m, j), SRC_X(m, j)) ? (src)[IN_INDEX((m) / PLANE, TAP_C(j), SRC_Y(m, j), SRC_X(m, j))] : 0.0f)

#if ACTIVATION == 1
#define ACT(v) ((v) > 0.0f ? (v) : 0.0f)
#else
#define ACT(v) (v)
#endif

#if CONV_KERNEL == 0
// direct: PER_ITEM filters of one pixel per work-item. One input value feeds all PER_ITEM filters;
// filters past K read filter K - 1's weights (never stored), so the tap loop has no test.
__kernel __attribute__((reqd_work_group_size(GX, GY, 1)))
void conv_direct(__global const float* image, __global const float* w, __global const float* b, __global float* out) {
    const int x = get_global_id(0), y = get_global_id(1), z = get_global_id(2);
    if (x >= CONV_W || y >= CONV_H) return;
    const int i = z / FILTER_BLOCKS, f0 = (z % FILTER_BLOCKS) * PER_ITEM;
    __global const float* wf[PER_ITEM];
    float acc[PER_ITEM];
    _Pragma("unroll") for (int f = 0; f < PER_ITEM; ++f) {
        wf[f] = w + min(f0 + f, CONV_K - 1) * TAPS;
        acc[f] = 0.0f;
    }
#if LAYOUT_NHWC
    // taps (r, s, c): the channels of one source pixel are contiguous
    for (int r = 0; r < KS; ++r) {
        const int sy = y + r - PAD;
        if ((uint)sy >= (uint)CONV_H) continue;
        for (int s = 0; s < KS; ++s) {
            const int sx = x + s - PAD;
            if ((uint)sx >= (uint)CONV_W) continue;
            __global const float* src = image + IN_INDEX(i, 0, sy, sx);
            const int j0 = (r * KS + s) * CONV_C;
            for (int c = 0; c < CONV_C; ++c) {
                const float v = src[c];
                _Pragma("unroll") for (int f = 0; f < PER_ITEM; ++f) acc[f] += v * wf[f][j0 + c];
            }
        }
    }
#else
    // taps (c, r, s): a channel plane at a time
    for (int c = 0; c < CONV_C; ++c) {
        __global const float* plane = image + IN_INDEX(i, c, 0, 0);
        for (int r = 0; r < KS; ++r) {
            const int sy = y + r - PAD;
            if ((uint)sy >= (uint)CONV_H) continue;
            for (int s = 0; s < KS; ++s) {
                const int sx = x + s - PAD;
                if ((uint)sx >= (uint)CONV_W) continue;
                const float v = plane[sy * CONV_W + sx];
                const int j = (c * KS + r) * KS + s;
                _Pragma("unroll") for (int f = 0; f < PER_ITEM; ++f) acc[f] += v * wf[f][j];
            }
        }
    }
#endif
    _Pragma("unroll") for (int f = 0; f < PER_ITEM; ++f) {
        const int k = f0 + f;
        if (k < CONV_K) {
            const float pre = acc[f] + b[k];
            out[OUT_AT(i, k, y, x)] = ACT(pre);
        }
    }
}

#elif CONV_KERNEL == 1
// im2col: cols[m, j] for every pixel m of the batch and tap j; neighbouring work-items write
// neighbouring taps of one row.
__kernel __attribute__((reqd_work_group_size(GX, GY, 1)))
void conv_im2col(__global const float* image, __global float* cols, const uint M) {
    const int j = get_global_id(0), m = get_global_id(1);
    if (j < TAPS && m < (int)M) cols[m * TAPS + j] = GATHER(image, m, j);
}

#else
// gemm's tiled kernel on the GEMM view: out[m, k] stored where the layout puts pixel m of filter k
// (nhwc: row-major (M, K) as gemm stores it); implicit, the input's slab gathered from the image.
#if !LAYOUT_NHWC
#define OUT_INDEX(m, n) ((((m) / PLANE) * N + (n)) * PLANE + (m) % PLANE)
#endif
#if IMPLICIT
#define X_AT(g, gk) GATHER(X, g, gk)
#endif
#include "gemm/gemm.cl"
#endif
