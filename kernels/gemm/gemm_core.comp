// The body of gemm.comp without its #version line, so a shader of another workload (conv2d-layer,
// mlp) can include it after its own #version and hooks. Read gemm.comp for the defines and bindings.
//
// Hooks, each defined before the include: OUT_INDEX(m, n), where output (m, n) is stored (default
// row-major (M, N)); X_AT(row, k) and W_AT(row, k), X[row, k] and W[row, k] as expressions for the
// scalar slab loads (default the matrices; conv2d-layer's implicit GEMM gathers X from its image).
// The row and column they get are clamped into range already: llvmpipe loads even where a guard
// is false, so a hook must not read outside its buffer for any clamped (row, k).
layout(local_size_x = GX, local_size_y = GY) in;

#ifndef KERNEL_DOT
#define KERNEL_DOT 0
#endif

uniform uint M;
uniform uint N;
uniform uint K;
uniform uint groups_n;
uniform uint group_count;
uniform uint k_begin;
uniform uint k_end;
uniform uint chunk_flags;

// HALF_STORAGE (1): X and W hold IEEE halves packed two to a uint (element i in word i / 2, low
// half first), unpacked to float on load (unpackHalf2x16: core GLSL 4.2, no 16-bit storage
// extension needed); X4 / W4 then hold 4 halves per uvec2. Slabs, sums, b and out stay float.
#ifndef HALF_STORAGE
#define HALF_STORAGE 0
#endif
#if HALF_STORAGE
#define ELEM uint
#define ELEM4 uvec2
#define LOAD1(A, i) (unpackHalf2x16(A[(i) >> 1u])[(i) & 1u])
#define LOAD4(A4, i4) vec4(unpackHalf2x16(A4[i4].x), unpackHalf2x16(A4[i4].y))
#else
#define ELEM float
#define ELEM4 vec4
#define LOAD1(A, i) (A[i])
#define LOAD4(A4, i4) (A4[i4])
#endif

layout(std430, binding = 0) readonly buffer Xb { ELEM X[]; };
layout(std430, binding = 1) readonly buffer Wb { ELEM W[]; };
layout(std430, binding = 2) readonly buffer Bb { float b[]; };
layout(std430, binding = 3) buffer Ob { float outv[]; };
#if VEC4_GLOBAL
layout(std430, binding = 4) readonly buffer X4b { ELEM4 X4[]; };
layout(std430, binding = 5) readonly buffer W4b { ELEM4 W4[]; };
#endif

#ifndef OUT_INDEX
#define OUT_INDEX(m, n) ((m) * N + (n))
#endif
#ifndef X_AT
#define X_AT(row, k) LOAD1(X, (row) * K + (k))
#endif
#ifndef W_AT
#define W_AT(row, k) LOAD1(W, (row) * K + (k))
#endif

float activate(float v) {
#if ACTIVATION == 2
    return 0.5 * v * (1.0 + tanh(GELU_C * (v + GELU_CUBIC * v * v * v)));
#elif ACTIVATION == 1
    return max(v, 0.0);
#else
    return v;
#endif
}

uint flat_group() { return gl_WorkGroupID.y * gl_NumWorkGroups.x + gl_WorkGroupID.x; }

// The partial sum an output starts from (a later k-chunk continues the one before it).
float start_sum(uint m, uint n) { return (chunk_flags & 1u) != 0u ? outv[OUT_INDEX(m, n)] : 0.0; }

void store(uint m, uint n, float sum) {
#if FUSED
    if ((chunk_flags & 2u) != 0u) {
        outv[OUT_INDEX(m, n)] = activate(sum + b[n]);
        return;
    }
#endif
    outv[OUT_INDEX(m, n)] = sum;
}

#if KERNEL_EPILOGUE
// The separate epilogue: one output per invocation, read back, biased, activated, stored again.
void main() {
    uint group = flat_group();
    if (group >= group_count) return;
    uint n = (group % groups_n) * uint(GX) + gl_LocalInvocationID.x;
    uint m = (group / groups_n) * uint(GY) + gl_LocalInvocationID.y;
    if (n < N && m < M) outv[OUT_INDEX(m, n)] = activate(outv[OUT_INDEX(m, n)] + b[n]);
}

#elif KERNEL_DOT
// dot-blocked (gemm.cl's gemm_dot): invocation (x, y) of the grid owns the WR x WC outputs at rows
// y WR + r and columns x WC + c, each a dot product read along k as vec4s (X4 / W4 where K % 4 == 0,
// else gathered from floats), multiplied lane by lane, the lanes summed at the end, then the k
// tail of the last chunk. No shared memory, no barrier. Chunks begin on a multiple of 4.
#if VEC4_GLOBAL
#define LOADV(A, A4, i) LOAD4(A4, (i) / 4u)
#else
#define LOADV(A, A4, i) vec4(LOAD1(A, i), LOAD1(A, (i) + 1u), LOAD1(A, (i) + 2u), LOAD1(A, (i) + 3u))
#endif
void main() {
    uint group = flat_group();
    if (group >= group_count) return;
    uint m0 = ((group / groups_n) * uint(GY) + gl_LocalInvocationID.y) * uint(WR);
    uint n0 = ((group % groups_n) * uint(GX) + gl_LocalInvocationID.x) * uint(WC);
    if (m0 >= M || n0 >= N) return;
    uint xrow[WR];
    uint wrow[WC];
    for (int r = 0; r < WR; ++r) xrow[r] = min(m0 + uint(r), M - 1u) * K;  // clamped: lanes load anyway
    for (int c = 0; c < WC; ++c) wrow[c] = min(n0 + uint(c), N - 1u) * K;
    vec4 acc[WR * WC];
    for (int i = 0; i < WR * WC; ++i) acc[i] = vec4(0.0);
    uint whole_end = k_begin + (k_end - k_begin) / 4u * 4u;
    for (uint k = k_begin; k < whole_end; k += 4u) {
        vec4 xv[WR];
        vec4 wv[WC];
        for (int r = 0; r < WR; ++r) xv[r] = LOADV(X, X4, xrow[r] + k);
        for (int c = 0; c < WC; ++c) wv[c] = LOADV(W, W4, wrow[c] + k);
        for (int r = 0; r < WR; ++r)
            for (int c = 0; c < WC; ++c) acc[r * WC + c] = fma(xv[r], wv[c], acc[r * WC + c]);
    }
    for (int r = 0; r < WR; ++r) {
        uint m = m0 + uint(r);
        if (m >= M) break;
        for (int c = 0; c < WC; ++c) {
            uint n = n0 + uint(c);
            if (n >= N) break;
            vec4 a = acc[r * WC + c];
            float sum = start_sum(m, n) + ((a.x + a.y) + (a.z + a.w));
            for (uint k = whole_end; k < k_end; ++k) sum += X_AT(m, k) * W_AT(n, k);
            store(m, n, sum);
        }
    }
}

#elif KERNEL_NAIVE
void main() {
    uint group = flat_group();
    if (group >= group_count) return;
    uint n = (group % groups_n) * uint(TN) + gl_LocalInvocationID.x;
    uint m = (group / groups_n) * uint(TM) + gl_LocalInvocationID.y;
    if (n >= N || m >= M) return;
    float sum = start_sum(m, n);
    for (uint k = k_begin; k < k_end; ++k) sum += X_AT(m, k) * W_AT(n, k);
    store(m, n, sum);
}

#else
#define ITEMS (GX * GY)
shared float xs[BUFFERS * TK * TM];  // [buffer][k][row]: k-major, rows of a k side by side
shared float ws[BUFFERS * TK * TN];

// Stage rows [row0, row0 + ROWS) x columns [k0, k0 + TK) of A into slab `buf`, transposed; zeros
// past the ends (and past this chunk's k_end, so a chunk never sums its neighbour's columns).
#if VEC4_GLOBAL
#define LOAD_SLAB(S, AT, A4, ROWS, row0, ROW_END, buf, k0)                                 \
    for (uint i = lid; i < uint(ROWS * (TK / 4)); i += uint(ITEMS)) {                     \
        uint row = i / uint(TK / 4), col = (i % uint(TK / 4)) * 4u;                       \
        uint g = min((row0) + row, (ROW_END) - 1u), gk = (k0) + col;  /* clamped row */   \
        vec4 v = vec4(0.0);                                                                \
        if ((row0) + row < (ROW_END)) {                                                    \
            if (gk + 3u < k_end) v = LOAD4(A4, (g * K + gk) / 4u);                         \
            else for (uint j = 0u; j < 4u; ++j)                                            \
                if (gk + j < k_end) v[j] = AT(g, min(gk + j, K - 1u));                     \
        }                                                                                  \
        uint at = (buf) * uint(TK * ROWS) + col * uint(ROWS) + row;                        \
        S[at] = v.x;                                                                       \
        S[at + uint(ROWS)] = v.y;                                                          \
        S[at + 2u * uint(ROWS)] = v.z;                                                     \
        S[at + 3u * uint(ROWS)] = v.w;                                                     \
    }
#else
#define LOAD_SLAB(S, AT, A4, ROWS, row0, ROW_END, buf, k0)                                 \
    for (uint i = lid; i < uint(ROWS * TK); i += uint(ITEMS)) {                           \
        uint row = i / uint(TK), col = i % uint(TK);                                       \
        uint g = (row0) + row, gk = (k0) + col;                                            \
        float v = AT(min(g, (ROW_END) - 1u), min(gk, K - 1u));  /* clamped: lanes load anyway */ \
        S[(buf) * uint(TK * ROWS) + col * uint(ROWS) + row] = (g < (ROW_END) && gk < k_end) ? v : 0.0; \
    }
#endif

#define LOAD(buf, k0)                                          \
    {                                                          \
        LOAD_SLAB(xs, X_AT, X4, TM, m0, M, buf, k0)            \
        LOAD_SLAB(ws, W_AT, W4, TN, n0, N, buf, k0)            \
    }

#if VEC4
#define CW (WC / 4)
vec4 acc[WR * CW];
#define MULTIPLY(buf)                                                                      \
    for (int kk = 0; kk < TK; ++kk) {                                                      \
        uint xrow = (buf) * uint(TK * TM) + uint(kk * TM) + ty * uint(WR);                 \
        uint wrow = (buf) * uint(TK * TN) + uint(kk * TN) + tx * uint(WC);                 \
        for (int q = 0; q < CW; ++q) {                                                     \
            uint at = wrow + uint(4 * q);                                                  \
            vec4 w = vec4(ws[at], ws[at + 1u], ws[at + 2u], ws[at + 3u]);                  \
            for (int r = 0; r < WR; ++r) acc[r * CW + q] += xs[xrow + uint(r)] * w;        \
        }                                                                                  \
    }
#else
float acc[WR * WC];
#define MULTIPLY(buf)                                                                      \
    for (int kk = 0; kk < TK; ++kk) {                                                      \
        uint xrow = (buf) * uint(TK * TM) + uint(kk * TM) + ty * uint(WR);                 \
        uint wrow = (buf) * uint(TK * TN) + uint(kk * TN) + tx;                            \
        float w[WC];                                                                       \
        for (int c = 0; c < WC; ++c) w[c] = ws[wrow + uint(c * GX)];                       \
        for (int r = 0; r < WR; ++r) {                                                     \
            float a = xs[xrow + uint(r)];                                                  \
            for (int c = 0; c < WC; ++c) acc[r * WC + c] += a * w[c];                      \
        }                                                                                  \
    }
#endif

void main() {
    uint group = flat_group();
    if (group >= group_count) return;  // the whole group: no barrier is left waiting
    uint tx = gl_LocalInvocationID.x, ty = gl_LocalInvocationID.y;
    uint lid = ty * uint(GX) + tx;
    uint m0 = (group / groups_n) * uint(TM), n0 = (group % groups_n) * uint(TN);
    // each output's start (0, or the previous chunk's partial sum), clamped reads past the ends
    for (int r = 0; r < WR; ++r) {
        uint m = min(m0 + ty * uint(WR) + uint(r), M - 1u);
#if VEC4
        for (int q = 0; q < CW; ++q) {
            uint n = n0 + tx * uint(WC) + uint(4 * q);
            vec4 s = vec4(0.0);
            for (uint j = 0u; j < 4u; ++j) s[j] = start_sum(m, min(n + j, N - 1u));
            acc[r * CW + q] = s;
        }
#else
        for (int c = 0; c < WC; ++c) acc[r * WC + c] = start_sum(m, min(n0 + tx + uint(c * GX), N - 1u));
#endif
    }
#if BUFFERS == 2
    LOAD(0u, k_begin)
    barrier();
    uint s = 0u;
    for (uint k0 = k_begin; k0 < k_end; k0 += uint(TK), ++s) {
        uint cur = s & 1u;
        if (k0 + uint(TK) < k_end) LOAD(cur ^ 1u, k0 + uint(TK))
        MULTIPLY(cur)
        barrier();
    }
#else
    for (uint k0 = k_begin; k0 < k_end; k0 += uint(TK)) {
        LOAD(0u, k0)
        barrier();
        MULTIPLY(0u)
        barrier();
    }
#endif
    for (int r = 0; r < WR; ++r) {
        uint m = m0 + ty * uint(WR) + uint(r);
        if (m >= M) break;
#if VEC4
        for (int q = 0; q < CW; ++q) {
            uint n = n0 + tx * uint(WC) + uint(4 * q);
            vec4 v = acc[r * CW + q];
            for (uint j = 0u; j < 4u; ++j) if (n + j < N) store(m, n + j, v[j]);
        }
#else
        for (int c = 0; c < WC; ++c) {
            uint n = n0 + tx + uint(c * GX);
            if (n < N) store(m, n, acc[r * WC + c]);
        }
#endif
    }
}
#endif
