#version 430
// Dense layer core out = act(X @ W^T + b): the GLSL twin of gemm.cl, on the launch geometry of
// gpgpu/workloads/gemm/geometry.py. Row-major float buffers: X (M, K), W (N, K), b (N), out (M, N).
//
// Injected after #version: KERNEL_EPILOGUE / KERNEL_DOT / KERNEL_NAIVE (the entry this program is;
// none: the tiled kernel), TM x TN (output tile; naive: the group shape), TK, WR x WC (outputs per invocation),
// GX x GY (the work-group), VEC4 (vec4 local reads and accumulators; VEC4_GLOBAL: vec4 global loads
// too, only where K % 4 == 0 so every row starts on a vec4), BUFFERS (2: double-buffered slabs),
// FUSED, ACTIVATION (0 none, 1 relu, 2 gelu tanh form), GELU_C, GELU_CUBIC.
// Uniforms: M, N, K; groups_n (work-groups along n; the host folds all of them into a 2-D
// dispatch and group_count says how many are real); k_begin / k_end (the columns this dispatch
// sums: llvmpipe ends every loop after 65535 trips, so there the host splits k into chunks) and
// chunk_flags (1: start from the partial sums in out; 2: last chunk, finish the outputs).
// Bindings: 0 X, 1 W, 2 b, 3 out, 4 X as vec4, 5 W as vec4.
//
// The body is gemm_core.comp (included here), so other workloads' shaders can include it after
// their own #version and hooks.
#include "gemm/gemm_core.comp"
