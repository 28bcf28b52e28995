"""Dense layer core out = act(X @ W^T + b) in NVIDIA Warp: the twin of gemm.cl. Row-major 2-D
arrays X (M, K), W (N, K), out (M, N); b as a (1, N) array so a tile of it broadcasts over rows.

Kernel factories (`functools.cache`d, one Warp module each via module="unique") capture what is
swept as compile-time constants (the activation, the fused epilogue, the register block, the tile,
the storage of X and W: float32, or float16 arrays converted to float32 as they are read, the
sums in float32); the sizes are arguments.

- simt-naive: one output per thread, its rows of X and W from global memory.
- simt-tiled: an R x C block of outputs per thread, accumulated in a register matrix: each X value
  is used C times and each W value R times. Warp's SIMT code has no addressable shared memory,
  so this is the register half of blocking only.
- tile-api: a block loads TM x TK and TN x TK slabs with wp.tile_load (zeros past the ends),
  wp.tile_matmul accumulates X_slab @ W_slab^T into a TM x TN tile (cuBLASDx on CUDA, a scalar GEMM
  on the CPU), then the bias tile is broadcast over the rows, the activation applied by tile_map,
  and wp.tile_store writes what lies inside out.
- tile-prefetch: tile-api with the next slabs loaded into register tiles while the current pair
  multiplies (the register preload of Warp's benchmark_tile_matmul_pipelined), so the global loads
  of slab s + 1 overlap slab s's tile_matmul: the tile API's double buffering.
- epilogue: the separate pass, one output per thread.
"""

# no `from __future__ import annotations`: Warp reads the closures' types from live annotations

import functools
import math

import warp as wp

GELU_C = math.sqrt(2.0 / math.pi)
GELU_CUBIC = 0.044715


@wp.func
def act_none(v: float):
    return v


@wp.func
def act_relu(v: float):
    return wp.max(v, 0.0)


@wp.func
def act_gelu(v: float):
    return 0.5 * v * (1.0 + wp.tanh(wp.float32(GELU_C) * (v + wp.float32(GELU_CUBIC) * v * v * v)))


ACTIVATIONS = {"none": act_none, "relu": act_relu, "gelu": act_gelu}
STORAGE = {"fp32": wp.float32, "fp16": wp.float16}  # the element type of X and W


@functools.cache
def naive_kernel(activation: str, fused: bool, storage: str = "fp32"):
    act, elem = ACTIVATIONS[activation], STORAGE[storage]

    @wp.kernel(module="unique", enable_backward=False)
    def gemm_naive(X: wp.array2d[elem], W: wp.array2d[elem], b: wp.array2d[float], out: wp.array2d[float],
                   M: int, N: int, K: int):
        m, n = wp.tid()
        if m < M and n < N:
            s = float(0.0)
            for k in range(K):
                s += wp.float32(X[m, k]) * wp.float32(W[n, k])
            if wp.static(fused):
                out[m, n] = act(s + b[0, n])
            else:
                out[m, n] = s

    return gemm_naive


@functools.cache
def blocked_kernel(activation: str, fused: bool, rows: int, cols: int, storage: str = "fp32"):
    """Thread (i, j) owns out[i R + r, j C + c]; rows and columns past the ends read row M - 1 or
    N - 1 (never stored), so the inner loop has no test."""
    act, elem = ACTIVATIONS[activation], STORAGE[storage]
    Block = wp.types.matrix(shape=(rows, cols), dtype=wp.float32)

    @wp.kernel(module="unique", enable_backward=False, module_options={"max_unroll": max(16, rows, cols)})
    def gemm_blocked(X: wp.array2d[elem], W: wp.array2d[elem], b: wp.array2d[float], out: wp.array2d[float],
                     M: int, N: int, K: int):
        i, j = wp.tid()
        m0 = i * rows
        n0 = j * cols
        acc = Block()
        for k in range(K):
            for r in range(rows):
                a = wp.float32(X[wp.min(m0 + r, M - 1), k])
                for c in range(cols):
                    acc[r, c] = acc[r, c] + a * wp.float32(W[wp.min(n0 + c, N - 1), k])
        for r in range(rows):
            for c in range(cols):
                m = m0 + r
                n = n0 + c
                if m < M and n < N:
                    if wp.static(fused):
                        out[m, n] = act(acc[r, c] + b[0, n])
                    else:
                        out[m, n] = acc[r, c]

    return gemm_blocked


@functools.cache
def tile_kernel(activation: str, fused: bool, tm: int, tn: int, tk: int, storage: str = "fp32",
                prefetch: bool = False):
    """launch_tiled over (ceil(M / TM), ceil(N / TN)) blocks; `slabs` = ceil(K / TK). Half storage:
    the slabs are loaded as float16 tiles and converted (tile_astype) before the float32 matmul.
    prefetch (tile-prefetch): slab s + 1 is loaded into register tiles before slab s is multiplied;
    the loop's reassignment moves them into the shared tiles tile_matmul reads."""
    act, elem, half = ACTIVATIONS[activation], STORAGE[storage], storage == "fp16"

    @wp.kernel(module="unique", enable_backward=False)
    def gemm_tile(X: wp.array2d[elem], W: wp.array2d[elem], b: wp.array2d[float], out: wp.array2d[float],
                  slabs: int):
        i, j = wp.tid()
        acc = wp.tile_zeros(shape=(tm, tn), dtype=float)
        if wp.static(prefetch and half):
            xs = wp.tile_astype(wp.tile_load(X, shape=(tm, tk), offset=(i * tm, 0)), float)
            ws = wp.tile_astype(wp.tile_load(W, shape=(tn, tk), offset=(j * tn, 0)), float)
            for s in range(1, slabs):
                x_next = wp.tile_astype(wp.tile_load(X, shape=(tm, tk), offset=(i * tm, s * tk)), float)
                w_next = wp.tile_astype(wp.tile_load(W, shape=(tn, tk), offset=(j * tn, s * tk)), float)
                wp.tile_matmul(xs, wp.tile_transpose(ws), acc)
                xs = x_next
                ws = w_next
            wp.tile_matmul(xs, wp.tile_transpose(ws), acc)
        elif wp.static(prefetch):
            xs = wp.tile_load(X, shape=(tm, tk), offset=(i * tm, 0), storage="register")
            ws = wp.tile_load(W, shape=(tn, tk), offset=(j * tn, 0), storage="register")
            for s in range(1, slabs):
                x_next = wp.tile_load(X, shape=(tm, tk), offset=(i * tm, s * tk), storage="register")
                w_next = wp.tile_load(W, shape=(tn, tk), offset=(j * tn, s * tk), storage="register")
                wp.tile_matmul(xs, wp.tile_transpose(ws), acc)
                xs = x_next
                ws = w_next
            wp.tile_matmul(xs, wp.tile_transpose(ws), acc)
        else:
            for s in range(slabs):
                if wp.static(half):
                    xs = wp.tile_astype(wp.tile_load(X, shape=(tm, tk), offset=(i * tm, s * tk)), float)
                    ws = wp.tile_astype(wp.tile_load(W, shape=(tn, tk), offset=(j * tn, s * tk)), float)
                else:
                    xs = wp.tile_load(X, shape=(tm, tk), offset=(i * tm, s * tk), storage="shared")
                    ws = wp.tile_load(W, shape=(tn, tk), offset=(j * tn, s * tk), storage="shared")
                wp.tile_matmul(xs, wp.tile_transpose(ws), acc)
        if wp.static(fused):
            # wp.static: a function passed to tile_map as a plain closure is left out of the module's
            # hash, so every activation would share the first one's compiled module
            bias = wp.tile_broadcast(wp.tile_load(b, shape=(1, tn), offset=(0, j * tn)), shape=(tm, tn))
            wp.tile_store(out, wp.tile_map(wp.static(act), acc + bias), offset=(i * tm, j * tn))
        else:
            wp.tile_store(out, acc, offset=(i * tm, j * tn))

    return gemm_tile


@functools.cache
def epilogue_kernel(activation: str):
    act = ACTIVATIONS[activation]

    @wp.kernel(module="unique", enable_backward=False)
    def gemm_epilogue(b: wp.array2d[float], out: wp.array2d[float]):
        m, n = wp.tid()
        out[m, n] = act(out[m, n] + b[0, n])

    return gemm_epilogue
