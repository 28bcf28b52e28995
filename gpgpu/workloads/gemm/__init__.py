"""`gemm`: the core of a dense layer, out = act(X @ W^T + b), for any sizes M, N, K >= 1.

Layout (row-major everywhere, the PyTorch `Linear` convention): X is (M, K) (M rows of a batch),
W is (N, K) (one row of K weights per output feature), b is (N,), out is (M, N):

    out[m, n] = act(sum_k X[m, k] W[n, k] + b[n])

Both operands run along k contiguously, so every kernel reads rows of X and rows of W.

Activations: none (the identity), relu = max(x, 0), and GELU in its tanh form (Hendrycks and
Gimpel; the form BERT and GPT-2 use):

    gelu(x) = 0.5 x (1 + tanh(sqrt(2 / pi) (x + 0.044715 x^3)))

(it differs from the erf form by up to ~1e-3). Axis `epilogue`: `fused` adds the bias and applies
the activation in the GEMM kernel's store; `separate` stores X @ W^T and a second elementwise pass
reads it back, adds the bias, activates and stores again (the unfused layer: one more round trip of
out through memory).

Inputs (seeded NumPy, identical for every backend): data=normal draws X standard normal, W normal
with variance 1/K (a layer's usual initialisation, so outputs stay O(1) and GELU is not a plain
identity or zero) and b uniform in [-1, 1). data=integer draws X and W integers in [-3, 3] and b in
[-8, 8]: every partial sum is an integer below 9 K + 8 < 2^24 (K < 2^20), exact in float32 in any
order, so with activation none or relu the result must equal the reference bit for bit.

Axis `storage`: fp32 stores X and W as float32; fp16 stores them as IEEE half (binary16: 11-bit
significand) and every kernel converts on load (OpenCL vload_half, GLSL unpackHalf2x16 over packed
words, Warp float16 arrays), staging, multiplying and summing in float32; b and out stay float32.
Half storage is core in all three APIs (OpenCL C's vload_half needs no cl_khr_fp16), so every
device has it; fp16 arithmetic is a different study. The inputs are drawn as above and rounded to
half once, so the reference sees exactly the values the kernels read, and a product of two halves
is exact in float32 (11 + 11 significand bits <= 24): the float32 bound below holds unchanged.
Compulsory traffic counts 2 bytes per element of X and W.

Reference: NumPy float64 on the stored inputs. Past M = CHECK_ALL rows the reference is drawn for
CHECK_SAMPLE rows only (the first and last EDGE and a seeded draw of the rest) so a 4096^3 cell
checks in seconds; every output is still checked finite (outputs are NaN-poisoned before a run).

Tolerance. The pre-activation is a dot product of K + 1 terms (the bias as b[n] x 1). In float32
(u = 2^-24), whatever the order of the additions (one chain, a tile's blocking, SIMD lanes, FMA
contraction, a library's own blocking), Higham (3.5) bounds it by

    |pre - pre_ref| <= gamma_{K+1} (|X| @ |W|^T + |b|),   gamma_n = n u / (1 - n u),

elementwise. relu is 1-Lipschitz and exact, so it keeps that bound. GELU's slope is at most
GELU_SLOPE = 1.13 (max |gelu'| = 1.1289 at x = 2.42), so the pre-activation's error grows by that
much, and its own evaluation adds: the cubic and the scaling (GELU_ULPS u relative in the tanh
argument t, whose error tanh passes on with slope <= 1), tanh's own error (TANH_ABS absolute: a
floor generous enough for a GLSL or OpenCL tanh of a few ulp, or one computed from exp), and the
final multiply-adds (4 u |out|):

    |out - out_ref| <= 1.13 tol_pre + 0.5 |x| (GELU_ULPS u |t| + TANH_ABS) + 4 u |out_ref|.

Axis `math` (the library variant only): fp32, or tf32, the tensor cores' TensorFloat-32 mode
(cuBLAS with TF32 allowed, XLA at precision DEFAULT on an Ampere or later GPU), reported as its own
cells and checked against its own bound: TF32 keeps 10 of float32's 23 fraction bits of each input
(rounded or truncated: relative error up to TF32_U = 2^-10), so each product is off by up to
(2 TF32_U + TF32_U^2) relative before the float32 sum, and

    |pre - pre_ref| <= (2 TF32_U + TF32_U^2 + gamma_{K+1}) |X| @ |W|^T + gamma_{K+1} |b|.

A device without TF32 (every CPU) skips the tf32 cells with the reason.

The TF32 trap. The bounds above are worst cases, and at large K a TF32 product fits inside the
float32 one (at K = 4096 gamma_K is 2.4e-4 of the magnitudes, TF32's typical error ~1e-3 of the
result). So a float32 cell of normal data with at least STATISTICAL_MIN outputs checked also
passes a statistical test: random-signed float32 rounding errors add like a random walk, so the
relative L2 error of the whole result sits near sqrt(K) u; a result whose error is more than
STATISTICAL_FACTOR = 64 times that (and above STATISTICAL_FLOOR, for tanh's own error) computed
in something coarser than float32 (TF32, fp16 or bf16 math), however far inside the bound.

With data=integer and activation none/relu the bound is 0 (exact; under tf32 the small integers
are exact too). The bound is worst case:
measured errors of random data sit near sqrt(K) u, far inside it; a missing term, bias or a
transposed operand is far outside it.

Compulsory traffic: X, W and b read once, out written once, 4 (M K + N K + N + M N) bytes (fp16
storage: 2 (M K + N K) + 4 (N + M N)); work
2 M N K flops for the product plus EPILOGUE_FLOPS per output (bias and activation), judged
against the device's fma ceiling.
"""

from __future__ import annotations

import math

import numpy as np

from gpgpu.workloads.axes import Axis
from gpgpu.workloads.common import GROUP_SHAPES, group_axis
from gpgpu.workloads.shared.gemm_tiles import GELU_C, GELU_CUBIC, STORAGE_BYTES
from gpgpu.workloads.spec import Cell, Check, Readout, Traffic, Variant, Workload

U = 2.0**-24
TF32_U = 2.0**-10  # TF32 keeps 10 fraction bits of each input: relative error up to 2^-10 (truncated)
MATH = ("fp32", "tf32")
STATISTICAL_FACTOR = 64  # times float32's random-walk error level sqrt(K + 1) u: beyond it, not float32
STATISTICAL_FLOOR = 2.0**-16  # relative: below it the API's tanh, not the product, dominates
STATISTICAL_MIN = 256  # outputs checked before an L2 error says anything about the arithmetic
GELU_SLOPE = 1.13  # max |d gelu / dx| (1.1289 at x = 2.42)
GELU_ULPS = 8  # rounding of the tanh argument c (x + 0.044715 x^3), relative, in units of u
TANH_ABS = 2.0**-20  # absolute floor for the API's tanh (a few ulp of 1, or an exp-based tanh near 0)
# flops per output beyond the product: the bias add, then the activation (max; cubic, scale, tanh,
# add, two multiplies: tanh counted as one)
EPILOGUE_FLOPS = {"none": 1, "relu": 2, "gelu": 10}
CHECK_ALL = 512  # up to here every row is checked against the reference
CHECK_SAMPLE = 256  # rows checked beyond it
EDGE = 64  # of them, the first and last EDGE rows (the tail tiles)
ACTIVATIONS = ("none", "relu", "gelu")

# Work-group output tiles: TM rows of X x TN rows of W, TK columns of k staged per barrier.
TILES = ("8x8x8", "16x16x8", "16x16x16", "32x32x8", "32x32x16", "32x32x32", "64x64x8", "64x64x16",
         "64x64x32", "64x32x16", "32x64x16", "128x64x16", "64x128x16", "128x128x8", "128x128x16",
         "16x64x16", "16x128x16", "32x128x16", "16x256x16", "32x256x16", "8x128x32", "16x128x32",
         "64x64x64", "128x64x32", "128x128x32")
# Outputs per work-item for 2-D register blocking: R rows (m) x C columns (n).
BLOCKS = ("1x1", "1x4", "4x1", "2x2", "2x4", "4x2", "4x4", "4x8", "8x4", "8x8", "2x8", "8x2", "1x8", "1x16",
         "2x16", "4x16", "8x16", "16x4", "16x8")

AXES = [
    Axis("m", "count", (1024,), minimum=1, maximum=2**15, help="rows of X (the batch)"),
    Axis("n", "count", (1024,), minimum=1, maximum=2**15, help="rows of W (output features)"),
    Axis("depth", "count", (1024,), minimum=1, maximum=2**15,
         help="K: columns of X and W (input features), the depth of every dot product"),
    Axis("activation", "str", ("none",), choices=ACTIVATIONS,
         help="none, relu = max(x, 0), gelu = 0.5 x (1 + tanh(sqrt(2/pi) (x + 0.044715 x^3)))"),
    Axis("data", "str", ("normal",), choices=("normal", "integer"), role="data",
         help="normal: X ~ N(0, 1), W ~ N(0, 1/K), b ~ U[-1, 1); integer: small integers (exact sums)"),
    Axis("storage", "str", ("fp32",), choices=tuple(STORAGE_BYTES), role="memory",
         help="fp32: X and W stored as float32; fp16: stored as IEEE half, converted on load, summed in float32"),
    Axis("math", "str", ("fp32",), choices=MATH,
         help="library only: fp32, or tf32 (tensor cores' TensorFloat-32 inputs, float32 sums; its own bound)"),
    Axis("epilogue", "str", ("fused",), choices=("fused", "separate"), role="memory",
         help="fused: bias and activation in the GEMM's store; separate: a second elementwise pass over out"),
    group_axis("16x16", GROUP_SHAPES),
    Axis("tile", "str", ("32x32x16",), choices=TILES, role="launch",
         help="TMxTNxTK: the work-group's output tile (TM rows x TN columns) and the k-depth staged per barrier"),
    Axis("items", "int", (4,), minimum=1, maximum=16, role="launch",
         help="blocked-1d: outputs per work-item along m (a divisor of TM)"),
    Axis("block", "str", ("4x4",), choices=BLOCKS, role="launch",
         help="RxC: outputs per work-item, R rows (a divisor of TM) x C columns (a divisor of TN)"),
    Axis("tile_threads", "int", (128,), minimum=32, maximum=1024, role="launch",
         help="tile-api, tile-prefetch: threads of a Warp tile block sharing its tiles on CUDA (Warp runs a CPU "
              "block on one thread)"),
    Axis("vector", "int", (4,), minimum=4, maximum=16, role="launch",
         help="vec4: lanes of the vector type holding the block's C columns (4: float4; 8, 16: OpenCL's wider "
              "types); dot-blocked: lanes of the vectors read along k"),
]

EPILOGUE = ("epilogue",)
TILED_2D = ("epilogue", "tile", "block")
VARIANTS = [
    Variant("naive", "one output per work-item, X and W rows straight from global memory (caches only)",
            ("epilogue", "group")),
    Variant("tiled-local", "Nugteren's kernel 2: the group stages a TMxTK slab of X and a TNxTK slab of W in "
            "local memory per barrier, one output per work-item (a TNxTM work-group)",
            ("epilogue", "tile"), traits=frozenset({"local"})),
    Variant("blocked-1d", "tiled-local with `items` outputs per work-item along m: each staged W value is "
            "used that many times from a register (1-D register blocking)",
            ("epilogue", "tile", "items"), traits=frozenset({"local", "blocked"})),
    Variant("blocked-2d", "tiled-local with an RxC block of outputs per work-item (2-D register blocking: "
            "R + C local loads feed R x C multiply-adds)", TILED_2D, traits=frozenset({"local", "blocked"})),
    Variant("vec4", "blocked-2d with vector loads: global slabs read as float4 along k, each work-item's C "
            "contiguous columns read from local memory and accumulated as vectors of `vector` lanes",
            (*TILED_2D, "vector"),
            traits=frozenset({"local", "blocked", "vec4"})),
    Variant("prefetch", "blocked-2d with double-buffered local tiles: the next slab is loaded while the "
            "current one is multiplied, one barrier per slab", TILED_2D,
            traits=frozenset({"local", "blocked", "double-buffer"})),
    Variant("dot-blocked", "an RxC block of dot products per work-item (C contiguous columns), its R rows of X "
            "and C rows of W read along k as vectors of `vector` lanes, the lanes summed at the end; no local "
            "memory and no barrier (a CPU's shape: the caches stage the rows, and PoCL keeps the accumulators in "
            "registers, which it spills to memory across a barrier)", ("epilogue", "group", "block", "vector"),
            traits=frozenset({"blocked", "vec4"})),
    Variant("simt-naive", "Warp SIMT: one output per thread, rows from global memory", EPILOGUE),
    Variant("simt-tiled", "Warp SIMT with an RxC register block of outputs per thread (Warp's SIMT code has "
            "no addressable shared memory: the block is in registers only)", ("epilogue", "block"),
            traits=frozenset({"blocked"})),
    Variant("tile-api", "Warp's tile API: wp.tile_load slabs of X and W, wp.tile_matmul into a TMxTN "
            "accumulator tile (cuBLASDx on CUDA), bias and activation by tile_map, wp.tile_store",
            ("epilogue", "tile", "tile_threads"), traits=frozenset({"tile-api"})),
    Variant("tile-prefetch", "tile-api with the next slabs of X and W loaded into register tiles while the "
            "current pair multiplies (double buffering through the tile API)",
            ("epilogue", "tile", "tile_threads"), traits=frozenset({"tile-api", "double-buffer"})),
    Variant("library", "float32 GEMM of the library (NumPy: BLAS sgemm; jax.jit of jnp.dot at precision "
            "HIGHEST; CuPy: cuBLAS with TF32 off; math=tf32: TF32 allowed, as its own cells), then bias and "
            "activation as the library fuses them", ("math",), baseline=True),
]


def parse_tile(text: str) -> tuple[int, int, int]:
    tm, tn, tk = (int(v) for v in text.split("x"))
    return tm, tn, tk


def parse_work(text: str) -> tuple[int, int]:
    r, c = (int(v) for v in text.split("x"))
    return r, c


def gelu(x: np.ndarray) -> np.ndarray:
    return 0.5 * x * (1.0 + np.tanh(GELU_C * (x + GELU_CUBIC * x ** 3)))


def activate(x: np.ndarray, activation: str) -> np.ndarray:
    if activation == "relu":
        return np.maximum(x, 0.0)
    if activation == "gelu":
        return gelu(x)
    return x


def gamma(n: int) -> float:
    return n * U / (1.0 - n * U)


def check_rows(m: int) -> np.ndarray:
    """Rows the reference is drawn for: all up to CHECK_ALL, else the first and last EDGE and a
    seeded draw of the rest (sorted, distinct)."""
    if m <= CHECK_ALL:
        return np.arange(m)
    middle = np.random.default_rng(m).choice(np.arange(EDGE, m - EDGE), CHECK_SAMPLE - 2 * EDGE, replace=False)
    return np.sort(np.concatenate([np.arange(EDGE), middle, np.arange(m - EDGE, m)]))


def make_layer(m: int, n: int, k: int, data: str, rng: np.random.Generator,
               storage: str = "fp32") -> dict[str, np.ndarray]:
    layer = _draw_layer(m, n, k, data, rng)
    if storage == "fp16":  # rounded once: the reference and every kernel see the same half values
        layer["x"], layer["w"] = layer["x"].astype(np.float16), layer["w"].astype(np.float16)
    return layer


def _draw_layer(m: int, n: int, k: int, data: str, rng: np.random.Generator) -> dict[str, np.ndarray]:
    if data == "integer":
        x = rng.integers(-3, 4, (m, k)).astype(np.float32)
        w = rng.integers(-3, 4, (n, k)).astype(np.float32)
        b = rng.integers(-8, 9, n).astype(np.float32)
    else:
        x = rng.standard_normal((m, k), dtype=np.float32)
        w = (rng.standard_normal((n, k), dtype=np.float32) / np.float32(math.sqrt(k))).astype(np.float32)
        b = rng.uniform(-1.0, 1.0, n).astype(np.float32)
    return {"x": x, "w": w, "b": b}


def layer_reference(x: np.ndarray, w: np.ndarray, b: np.ndarray, rows: np.ndarray) -> dict[str, np.ndarray]:
    """float64 pre-activation and the magnitudes |X| @ |W|^T (+ |b|) of the given rows (the
    activation is applied by the check: the inputs, and so the reference, are shared by cells
    that differ in it)."""
    x64 = x[rows].astype(np.float64)
    w64 = w.astype(np.float64)
    b64 = b.astype(np.float64)
    pre = x64 @ w64.T + b64
    products = np.abs(x64) @ np.abs(w64).T
    return {"rows": rows, "pre": pre, "magnitude": products + np.abs(b64), "products": products}


def tolerance(pre: np.ndarray, out: np.ndarray, magnitude: np.ndarray, k: int, activation: str,
              exact: bool, products: np.ndarray | None = None, math_mode: str = "fp32") -> np.ndarray:
    """The elementwise bound of the module docstring; `products` (|X| @ |W|^T without the bias)
    is needed for math_mode tf32 only."""
    pre_tol = np.zeros_like(pre) if exact else gamma(k + 1) * magnitude
    if math_mode == "tf32" and not exact:
        pre_tol = pre_tol + (2 * TF32_U + TF32_U ** 2) * products
    if activation != "gelu":
        return pre_tol
    x = np.abs(pre)
    t = GELU_C * (x + GELU_CUBIC * x ** 3)
    own = 0.5 * x * (GELU_ULPS * U * t + TANH_ABS) + 4 * U * np.abs(out)
    return GELU_SLOPE * pre_tol + own


def check_layer(got: np.ndarray, reference: dict, k: int, activation: str, exact: bool,
                math_mode: str = "fp32") -> Check:
    rows = reference["rows"]
    m, n = got.shape
    if got.dtype != np.float32:
        return Check(False, math.inf, math.inf, 0.0, f"stored as {got.dtype}, want float32")
    if not np.all(np.isfinite(got)):
        bad = np.argwhere(~np.isfinite(got))
        r, c = bad[0]
        return Check(False, math.inf, math.inf, 0.0,
                     f"{len(bad)} non-finite outputs (NaN: never written), first out[{r}, {c}] = {got[r, c]}")
    want = activate(reference["pre"], activation)
    err = np.abs(got[rows].astype(np.float64) - want)
    tol = tolerance(reference["pre"], want, reference["magnitude"], k, activation, exact,
                    reference.get("products"), math_mode)
    over = err > tol
    worst = np.unravel_index(int(np.argmax(err - tol)), err.shape) if err.size else (0, 0)
    max_err = float(err.max(initial=0.0))
    rel = float(np.sqrt((err ** 2).sum() / max(float((want ** 2).sum()), 1e-300)))
    checked = "every row" if rows.size == m else f"{rows.size} of {m} rows"
    kind = "exact (integer data)" if exact and activation != "gelu" else f"gamma_{k + 1} bound"
    if math_mode == "tf32" and kind != "exact (integer data)":
        kind += " plus TF32's input rounding (2^-9 relative per product)"
    detail = (f"{checked} of {m}x{n} against the reference, {kind}; worst out[{rows[worst[0]]}, {worst[1]}]: "
              f"error {err[worst]:.3g} against {tol[worst]:.3g}")
    if over.any():
        detail += f"; {int(over.sum())} outputs out of bound"
    coarse = coarse_arithmetic(rel, k, err.size, exact, math_mode)
    if coarse:
        detail += "; " + coarse
    return Check(not over.any() and not coarse, max_err, rel, float(tol[worst]) if tol.size else 0.0, detail)


def coarse_arithmetic(rel: float, k: int, outputs: int, exact: bool, math_mode: str) -> str:
    """Why a float32 result's relative L2 error says it was not computed in float32 (the TF32 trap
    of the module docstring), or ""."""
    if math_mode != "fp32" or exact or outputs < STATISTICAL_MIN:
        return ""
    level = max(STATISTICAL_FACTOR * math.sqrt(k + 1) * U, STATISTICAL_FLOOR)
    if rel <= level:
        return ""
    return (f"relative L2 error {rel:.3g} is above {level:.3g} ({STATISTICAL_FACTOR} sqrt(K + 1) u): inside the "
            f"worst-case bound, but computed coarser than float32 (TF32 or half-precision math?)")


class Gemm(Workload):
    def make_inputs(self, params: dict, rng: np.random.Generator) -> dict[str, np.ndarray]:
        return make_layer(params["m"], params["n"], params["depth"], params["data"], rng,
                          params.get("storage", "fp32"))

    def reference(self, params: dict, inputs: dict) -> dict:
        return layer_reference(inputs["x"], inputs["w"], inputs["b"], check_rows(params["m"]))

    def check(self, cell: Cell, inputs: dict, reference: dict, outputs: dict,
              context: dict | None = None) -> Check:
        p = cell.p
        got = np.asarray(outputs["out"])
        want_shape = (p["m"], p["n"])
        if got.shape != want_shape:
            if got.size != p["m"] * p["n"]:
                return Check(False, math.inf, math.inf, 0.0, f"shape {got.shape}, want {want_shape}")
            got = got.reshape(want_shape)
        return check_layer(got, reference, p["depth"], p["activation"], p["data"] == "integer",
                           p.get("math", "fp32"))

    def traffic(self, cell: Cell) -> Traffic:
        """Compulsory: X, W and b read once, out written once; 2 M N K flops plus the epilogue's."""
        return compulsory(cell.p)

    def invalid(self, cell: Cell) -> str | None:
        from gpgpu.workloads.gemm.geometry import invalid_launch  # geometry imports this package

        return invalid_launch(cell.variant, cell.p)


def compulsory(p: dict) -> Traffic:
    m, n, k = p["m"], p["n"], p["depth"]
    element = STORAGE_BYTES[p.get("storage", "fp32")]
    flops = 2 * m * n * k + EPILOGUE_FLOPS[p["activation"]] * m * n
    return Traffic(bytes_read=element * (m * k + n * k) + 4 * n, bytes_written=4 * m * n, flops=flops, kind="fma")


WORKLOAD = Gemm(
    "gemm",
    "dense layer core out = act(X @ W^T + b), float32 sums over float32 or half storage, any M, N, K; "
    "fused or separate epilogue",
    AXES,
    problem_axes=("m", "n", "depth", "activation", "data", "storage"),
    variants=VARIANTS,
    input_axes=("m", "n", "depth", "data", "storage"),
    readout=Readout(pivots=("tile", "block", "epilogue"), table_pivot="tile", contrast="epilogue"),
    order=70,
)
