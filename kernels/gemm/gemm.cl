// Dense layer core out = act(X @ W^T + b): the OpenCL twin of gemm.comp and gemm_warp.py, on the
// launch geometry of gpgpu/workloads/gemm/geometry.py. Row-major: X (M, K), W (N, K), b (N), out (M, N).
//
// Defines: KERNEL_DOT (1: gemm_dot), else KERNEL_NAIVE (1: gemm_naive, 0: gemm_tiled), TM x TN (the
// work-group's output tile; naive: its group shape), TK (k-depth of a staged slab), WR x WC (outputs
// per work-item), GX x GY (the work-group: TN / WC along n, TM / WR along m), VEC4 (float4 global
// loads; local reads and accumulators as vectors of VW lanes, VW dividing WC; gemm_dot: VW lanes
// along k),
// BUFFERS (2: double-buffered slabs, the next loaded while the current is multiplied), FUSED (1: bias
// and activation in the store; 0: store X @ W^T, gemm_epilogue adds them in a second pass),
// ACTIVATION (0 none, 1 relu, 2 gelu tanh form), GELU_C and GELU_CUBIC (float32 literals),
// HALF_STORAGE (1: X and W hold IEEE halves, converted to float on load; the slabs, the sums, b and
// out stay float. vload_half is core OpenCL C: half pointers need no cl_khr_fp16).
// Work-item (tx, ty) owns rows m0 + ty WR + r and columns n0 + tx + c GX (VEC4: n0 + tx WC + c).
//
// No helper functions: PoCL 3.0 calls even inline helpers out of line, so the hot pieces are macros.
//
// Hooks for a file that includes this one (conv2d-layer, mlp), each defined before the include:
// OUT_INDEX(m, n), where output (m, n) is stored (default row-major (M, N); a convolution stores
// NCHW); X_AT(g, k), X[g, k] as an expression (default none: slabs read X as a matrix; defined,
// X's slab is gathered element by element from it, the implicit GEMM's on-the-fly im2col).
#ifndef OUT_INDEX
#define OUT_INDEX(m, n) ((m) * N + (n))
#endif

// ELEM: how X and W are stored; LOAD1(A, i): element i of A as a float; LOAD4(p): 4 from p on.
#ifndef HALF_STORAGE
#define HALF_STORAGE 0
#endif
#if HALF_STORAGE
#define ELEM half
#define LOAD1(A, i) vload_half((i), (A))
#define LOAD4(p) vload_half4(0, (p))
#else
#define ELEM float
#define LOAD1(A, i) ((A)[i])
#define LOAD4(p) vload4(0, (p))
#endif

#if ACTIVATION == 2
#define ACTIVATE(v) (0.5f * (v) * (1.0f + tanh(GELU_C * ((v) + GELU_CUBIC * (v) * (v) * (v)))))
#elif ACTIVATION == 1
#define ACTIVATE(v) ((v) > 0.0f ? (v) : 0.0f)
#else
#define ACTIVATE(v) (v)
#endif

// bias and activation of one output (`pre` is a plain variable: ACTIVATE reads it several times)
#define FINISH(m, n, sum)                          \
    {                                              \
        const float pre = (sum) + b[n];            \
        out[OUT_INDEX(m, n)] = ACTIVATE(pre);      \
    }

#if FUSED
#define STORE(m, n, sum) FINISH(m, n, sum)
#else
#define STORE(m, n, sum) out[OUT_INDEX(m, n)] = (sum);
#endif

// The separate epilogue: one output per work-item, read back, biased, activated, stored again.
__kernel void gemm_epilogue(__global const float* b, __global float* out, const uint M, const uint N) {
    const uint n = get_global_id(0), m = get_global_id(1);
    if (n < N && m < M) FINISH(m, n, out[OUT_INDEX(m, n)])
}

#ifndef KERNEL_DOT
#define KERNEL_DOT 0
#endif
#define CAT_(a, b) a##b
#define CAT(a, b) CAT_(a, b)

#if KERNEL_DOT
// dot-blocked: work-item (x, y) of the grid owns the WR x WC outputs at rows y WR + r and columns
// x WC + c, each a dot product of a row of X and a row of W read along k as vectors of VW lanes
// (multiplied lane by lane, the lanes summed at the end, then the k tail past the last whole
// vector). No local memory and no barrier: PoCL keeps what lives across a barrier in memory, so
// a barrier-free kernel is the one whose WR x WC vector accumulators stay in registers, and the
// CPU's caches stage the rows. Rows past M (columns past N) read the last row and store nothing.
typedef CAT(float, VW) dot_t;
#if HALF_STORAGE
#define LOADV(i, p) CAT(vload_half, VW)((i), (p))
#else
#define LOADV(i, p) CAT(vload, VW)((i), (p))
#endif
__kernel __attribute__((reqd_work_group_size(GX, GY, 1)))
void gemm_dot(__global const ELEM* X, __global const ELEM* W, __global const float* b, __global float* out,
              const uint M, const uint N, const uint K) {
    const int m0 = get_global_id(1) * WR, n0 = get_global_id(0) * WC;
    __global const ELEM* x[WR];
    __global const ELEM* w[WC];
    _Pragma("unroll") for (int r = 0; r < WR; ++r) x[r] = X + min(m0 + r, (int)M - 1) * K;
    _Pragma("unroll") for (int c = 0; c < WC; ++c) w[c] = W + min(n0 + c, (int)N - 1) * K;
    dot_t acc[WR][WC];
    _Pragma("unroll") for (int r = 0; r < WR; ++r)
        _Pragma("unroll") for (int c = 0; c < WC; ++c) acc[r][c] = (dot_t)(0.0f);
    const int whole = (int)K / VW;
    for (int kv = 0; kv < whole; ++kv) {
        dot_t xv[WR], wv[WC];
        _Pragma("unroll") for (int r = 0; r < WR; ++r) xv[r] = LOADV(kv, x[r]);
        _Pragma("unroll") for (int c = 0; c < WC; ++c) wv[c] = LOADV(kv, w[c]);
        _Pragma("unroll") for (int r = 0; r < WR; ++r)
            _Pragma("unroll") for (int c = 0; c < WC; ++c) acc[r][c] = fma(xv[r], wv[c], acc[r][c]);
    }
    _Pragma("unroll") for (int r = 0; r < WR; ++r) {
        if (m0 + r >= (int)M) break;
        _Pragma("unroll") for (int c = 0; c < WC; ++c) {
            float lanes[VW];
            CAT(vstore, VW)(acc[r][c], 0, lanes);
            float sum = 0.0f;
            _Pragma("unroll") for (int j = 0; j < VW; ++j) sum += lanes[j];
            for (int k = whole * VW; k < (int)K; ++k) sum += LOAD1(x[r], k) * LOAD1(w[c], k);
            if (n0 + c < (int)N) STORE(m0 + r, n0 + c, sum)
        }
    }
}

#elif KERNEL_NAIVE
// naive: one output per work-item, its rows of X and W straight from global memory.
__kernel __attribute__((reqd_work_group_size(TN, TM, 1)))
void gemm_naive(__global const ELEM* X, __global const ELEM* W, __global const float* b, __global float* out,
                const uint M, const uint N, const uint K) {
    const uint n = get_global_id(0), m = get_global_id(1);
    if (n >= N || m >= M) return;
    __global const ELEM* x = X + m * K;
    __global const ELEM* w = W + n * K;
    float sum = 0.0f;
    for (uint k = 0; k < K; ++k) sum += LOAD1(x, k) * LOAD1(w, k);
    STORE(m, n, sum)
}

#else
#define ITEMS (GX * GY)
#if VEC4
typedef CAT(float, VW) vec_t;  // the vector of the vec4 variant: 4 lanes, or 8 / 16 (AVX-512 on a CPU)
#define VLOAD CAT(vload, VW)
#define VSTORE CAT(vstore, VW)
#endif

// Stage rows [row0, row0 + ROWS) x columns [k0, k0 + TK) of A (ld K) into slab[TK][ROWS],
// transposed (k-major: the multiply reads a run of rows or columns at one k); zeros past the ends.
#if VEC4
#define LOAD_SLAB(slab, A, ROWS, row0, ROW_END, k0)                                              \
    for (int i = lid; i < (ROWS) * (TK / 4); i += ITEMS) {                                       \
        const int row = i / (TK / 4), col = (i % (TK / 4)) * 4;                                  \
        const int g = (row0) + row, gk = (k0) + col;                                             \
        float4 v = (float4)(0.0f);                                                               \
        if (g < (ROW_END)) {                                                                     \
            __global const ELEM* src = (A) + g * K + gk;                                         \
            if (gk + 3 < (int)K) v = LOAD4(src);                                                 \
            else {                                                                               \
                if (gk < (int)K) v.x = LOAD1(src, 0);                                            \
                if (gk + 1 < (int)K) v.y = LOAD1(src, 1);                                        \
                if (gk + 2 < (int)K) v.z = LOAD1(src, 2);                                        \
            }                                                                                    \
        }                                                                                        \
        slab[col][row] = v.x;                                                                    \
        slab[col + 1][row] = v.y;                                                                \
        slab[col + 2][row] = v.z;                                                                \
        slab[col + 3][row] = v.w;                                                                \
    }
#else
#define LOAD_SLAB(slab, A, ROWS, row0, ROW_END, k0)                                              \
    for (int i = lid; i < (ROWS) * TK; i += ITEMS) {                                             \
        const int row = i / TK, col = i % TK;                                                    \
        const int g = (row0) + row, gk = (k0) + col;                                             \
        slab[col][row] = (g < (ROW_END) && gk < (int)K) ? LOAD1(A, g * K + gk) : 0.0f;            \
    }
#endif

// A gathered X slab: element loads through the includer's X_AT (zero past the ends, as above).
#define GATHER_SLAB(slab, AT, ROWS, row0, ROW_END, k0)                                           \
    for (int i = lid; i < (ROWS) * TK; i += ITEMS) {                                             \
        const int row = i / TK, col = i % TK;                                                    \
        const int g = (row0) + row, gk = (k0) + col;                                             \
        slab[col][row] = (g < (ROW_END) && gk < (int)K) ? AT(g, gk) : 0.0f;                      \
    }

#ifdef X_AT
#define LOAD_X(buf, k0) GATHER_SLAB(xs[buf], X_AT, TM, m0, (int)M, k0)
#else
#define LOAD_X(buf, k0) LOAD_SLAB(xs[buf], X, TM, m0, (int)M, k0)
#endif

#define LOAD(buf, k0)                                             \
    {                                                             \
        LOAD_X(buf, k0)                                           \
        LOAD_SLAB(ws[buf], W, TN, n0, (int)N, k0)                 \
    }

#ifndef PAD
#define PAD 0  // floats after each k-row of a slab (the staged prefetch: 4, see below)
#endif
#ifndef STAGED
#define STAGED 0
#endif

#if BUFFERS == 2 && !VEC4 && STAGED
// prefetch on a GPU (the host sets STAGED there) stages the next slab in registers: each
// work-item issues its global loads of slab s + 1 before multiplying slab s and writes them to
// local memory after it, so their latency hides behind the multiply (stored straight into local
// memory, a work-item waited on its loads first).
// Not on a CPU: PoCL ran the staged 128x128x8 8x8 prefetch 19x slower at 1024^3 than the direct one.
// A slab's k-rows are PAD = 4 floats longer: the transposing write puts consecutive work-items
// TM + 4 floats apart, 4 banks, instead of TM (a multiple of 32: every one in the same bank).
#define STAGE_X ((TM * TK + ITEMS - 1) / ITEMS)  // slab elements a work-item carries
#define STAGE_W ((TN * TK + ITEMS - 1) / ITEMS)
#ifdef X_AT
#define X_ELEM(g, gk) X_AT(g, gk)
#else
#define X_ELEM(g, gk) LOAD1(X, (g) * K + (gk))
#endif
#define W_ELEM(g, gk) LOAD1(W, (g) * K + (gk))
#define FETCH_SLAB(regs, ELEMENT, ROWS, row0, ROW_END, k0, PER)                                  \
    _Pragma("unroll") for (int j = 0; j < (PER); ++j) {                                          \
        const int i = lid + j * ITEMS, row = i / TK, col = i % TK;                               \
        const int g = (row0) + row, gk = (k0) + col;                                             \
        regs[j] = (i < (ROWS) * TK && g < (ROW_END) && gk < (int)K) ? ELEMENT(g, gk) : 0.0f;     \
    }
#define PUT_SLAB(slab, regs, ROWS, PER)                                                          \
    _Pragma("unroll") for (int j = 0; j < (PER); ++j) {                                          \
        const int i = lid + j * ITEMS;                                                           \
        if (i < (ROWS) * TK) slab[i % TK][i / TK] = regs[j];                                     \
    }
#define FETCH(k0)                                                                                \
    {                                                                                            \
        FETCH_SLAB(xr, X_ELEM, TM, m0, (int)M, k0, STAGE_X)                                      \
        FETCH_SLAB(wr, W_ELEM, TN, n0, (int)N, k0, STAGE_W)                                      \
    }
#define PUT(buf)                                                                                 \
    {                                                                                            \
        PUT_SLAB(xs[buf], xr, TM, STAGE_X)                                                       \
        PUT_SLAB(ws[buf], wr, TN, STAGE_W)                                                       \
    }
#endif

// QUAD (the staged prefetch with R and C multiples of 4): a work-item owns its rows and columns
// in runs of 4, rows m0 + 4 ty + j + 4 GY q and columns n0 + 4 tx + j + 4 GX q (j < 4), so each k
// reads them from the slabs as float4s: neighbouring work-items read neighbouring 16 bytes, no two
// in one bank, a quarter of the loads of one float each (the other layout reads W a float at a
// time, GX apart, which on NVIDIA made the multiply wait on local memory).
#if BUFFERS == 2 && !VEC4 && STAGED && WR % 4 == 0 && WC % 4 == 0
#define QUAD 1
#else
#define QUAD 0
#endif
#define ROW_OF(r) (QUAD ? 4 * ty + (r) % 4 + 4 * GY * ((r) / 4) : ty * WR + (r))  // within the tile
#define COL_OF(c) (QUAD ? 4 * tx + (c) % 4 + 4 * GX * ((c) / 4) : tx + (c) * GX)

// One slab's multiply-adds: WR values of X and WC of W per k feed WR x WC accumulators
// (VEC4: the WC columns as WC / VW vectors of VW lanes).
#if VEC4
#define MULTIPLY(buf)                                                           \
    for (int kk = 0; kk < TK; ++kk) {                                           \
        float a[WR];                                                            \
        vec_t w[WC / VW];                                                       \
        _Pragma("unroll") for (int r = 0; r < WR; ++r) a[r] = xs[buf][kk][ty * WR + r];          \
        _Pragma("unroll") for (int q = 0; q < WC / VW; ++q) w[q] = VLOAD(0, &ws[buf][kk][tx * WC + VW * q]); \
        _Pragma("unroll") for (int r = 0; r < WR; ++r)                                           \
            _Pragma("unroll") for (int q = 0; q < WC / VW; ++q) acc[r][q] += a[r] * w[q];        \
    }
#elif QUAD
#define QUAD_LOAD(dst, slab_row, first, STRIDE, COUNT)                                           \
    _Pragma("unroll") for (int q = 0; q < (COUNT) / 4; ++q) {                                    \
        const float4 v = ((__local const float4*)(slab_row))[(first) + q * (STRIDE)];            \
        dst[4 * q] = v.x; dst[4 * q + 1] = v.y; dst[4 * q + 2] = v.z; dst[4 * q + 3] = v.w;      \
    }
#define MULTIPLY(buf)                                                           \
    for (int kk = 0; kk < TK; ++kk) {                                           \
        float a[WR], w[WC];                                                     \
        QUAD_LOAD(a, xs[buf][kk], ty, GY, WR)                                   \
        QUAD_LOAD(w, ws[buf][kk], tx, GX, WC)                                   \
        _Pragma("unroll") for (int r = 0; r < WR; ++r)                                           \
            _Pragma("unroll") for (int c = 0; c < WC; ++c) acc[r][c] += a[r] * w[c];             \
    }
#else
#define MULTIPLY(buf)                                                           \
    for (int kk = 0; kk < TK; ++kk) {                                           \
        float a[WR], w[WC];                                                     \
        _Pragma("unroll") for (int r = 0; r < WR; ++r) a[r] = xs[buf][kk][ty * WR + r];          \
        _Pragma("unroll") for (int c = 0; c < WC; ++c) w[c] = ws[buf][kk][tx + c * GX];          \
        _Pragma("unroll") for (int r = 0; r < WR; ++r)                                           \
            _Pragma("unroll") for (int c = 0; c < WC; ++c) acc[r][c] += a[r] * w[c];             \
    }
#endif

// tiled (tiled-local: WR = WC = 1; blocked-1d: WC = 1; blocked-2d, vec4, prefetch): the group
// stages a TM x TK slab of X and a TN x TK slab of W per barrier and each work-item multiplies them
// into its WR x WC outputs held in registers.
__kernel __attribute__((reqd_work_group_size(GX, GY, 1)))
void gemm_tiled(__global const ELEM* X, __global const ELEM* W, __global const float* b, __global float* out,
                const uint M, const uint N, const uint K) {
    // 16-byte aligned: QUAD reads the slab k-rows (TM + PAD, TN + PAD floats, multiples of 4) as float4s
    __local float xs[BUFFERS][TK][TM + PAD] __attribute__((aligned(16)));
    __local float ws[BUFFERS][TK][TN + PAD] __attribute__((aligned(16)));
    const int tx = get_local_id(0), ty = get_local_id(1);
    const int lid = ty * GX + tx;
    const int m0 = get_group_id(1) * TM, n0 = get_group_id(0) * TN;
    const int slabs = ((int)K + TK - 1) / TK;
#if VEC4
    vec_t acc[WR][WC / VW];
    _Pragma("unroll") for (int r = 0; r < WR; ++r)
        _Pragma("unroll") for (int q = 0; q < WC / VW; ++q) acc[r][q] = (vec_t)(0.0f);
#else
    float acc[WR][WC];
    _Pragma("unroll") for (int r = 0; r < WR; ++r)
        _Pragma("unroll") for (int c = 0; c < WC; ++c) acc[r][c] = 0.0f;
#endif

#if BUFFERS == 2 && !VEC4 && STAGED
    // prefetch: slab s + 1 is in flight to registers while slab s is multiplied, then written to
    // the other buffer; the barrier that ends step s - 1 guarantees nobody still reads that buffer,
    // the one that ends step s that all of it is written before step s + 1 reads it.
    float xr[STAGE_X], wr[STAGE_W];
    FETCH(0)
    PUT(0)
    barrier(CLK_LOCAL_MEM_FENCE);
    for (int s = 0; s < slabs; ++s) {
        const int cur = s & 1;
        if (s + 1 < slabs) FETCH((s + 1) * TK)
        MULTIPLY(cur)
        if (s + 1 < slabs) PUT(cur ^ 1)
        barrier(CLK_LOCAL_MEM_FENCE);
    }
#elif BUFFERS == 2
    // double-buffered, loads straight into local memory (a CPU's prefetch, and the includers'):
    // slab s + 1 goes into the other buffer while slab s is multiplied; the barrier that ends step
    // s also guarantees nobody still reads the buffer step s + 1 overwrites.
    LOAD(0, 0)
    barrier(CLK_LOCAL_MEM_FENCE);
    for (int s = 0; s < slabs; ++s) {
        const int cur = s & 1;
        if (s + 1 < slabs) LOAD(cur ^ 1, (s + 1) * TK)
        MULTIPLY(cur)
        barrier(CLK_LOCAL_MEM_FENCE);
    }
#else
    for (int s = 0; s < slabs; ++s) {
        LOAD(0, s * TK)
        barrier(CLK_LOCAL_MEM_FENCE);
        MULTIPLY(0)
        barrier(CLK_LOCAL_MEM_FENCE);
    }
#endif

    _Pragma("unroll") for (int r = 0; r < WR; ++r) {
        const int m = m0 + ROW_OF(r);
        if (m >= (int)M) break;
#if VEC4
        _Pragma("unroll") for (int q = 0; q < WC / VW; ++q) {
            float lanes[VW];
            VSTORE(acc[r][q], 0, lanes);
            const int n = n0 + tx * WC + VW * q;
            _Pragma("unroll") for (int j = 0; j < VW; ++j)
                if (n + j < (int)N) STORE(m, n + j, lanes[j])
        }
#else
        _Pragma("unroll") for (int c = 0; c < WC; ++c) {
            const int n = n0 + COL_OF(c);
            if (n < (int)N) STORE(m, n, acc[r][c])
        }
#endif
    }
}
#endif
