"""`conv2d-layer`: a CNN convolution layer, float32, stride 1, zero "same" padding, bias and an
optional ReLU, over many channels (the single-channel image filter is `conv2d`, a different thing):

    out[i, k, y, x] = act(b[k] + sum_{c < C, r < R, s < R} w[k, c, r, s] in[i, c, y + r - P, x + s - P])

with P = R // 2 (R odd: same padding needs a centre) and in[...] = 0 outside the image; a
cross-correlation (no kernel flip), the PyTorch / cuDNN convention. Input N x C x H x W, weights
K x C x R x R, bias K, output N x K x H x W. Axis `layout`: nchw stores input and output
channel-planar (N, C, H, W), nhwc channel-interleaved (N, H, W, C), the weights K C R R in both.

Seen as a GEMM (what the im2col and implicit variants compute): M = N H W output pixels (rows),
N' = K filters (columns), depth C R R; X[m, j] is the input value under tap j of pixel m (the im2col
matrix), W' the weights flattened per filter in the same order of j: (c, r, s) for nchw, (r, s, c)
for nhwc (there the weights are reordered once at setup, as a library prepacks a layer's weights,
so that consecutive j read consecutive channels of one pixel).

Inputs (seeded NumPy, identical for every backend): data=normal draws the input standard normal,
the weights normal with variance 1 / (C R R) (He-style scaling, so outputs stay O(1) and ReLU
keeps about half) and the bias uniform in [-1, 1). data=integer draws input and weights as integers
in [-3, 3] and the bias in [-8, 8]: every partial sum is an integer of magnitude at most
9 C R R + 8 < 2^24, exact in float32 in any order, so the result must equal the reference bit for bit.

Reference: NumPy float64 on the float32 inputs (im2col by stride tricks and a matmul, per image).

Tolerance. A pre-activation is a dot product of C R R + 1 terms (the bias as b x 1); whatever the
order of its additions (one chain, tiles, SIMD lanes, FMA contraction, a library's own blocking),
Higham (3.5) bounds it elementwise by

    |pre - pre_ref| <= gamma_{C R R + 1} (|in| conv |w| + |b|),   gamma_n = n u / (1 - n u), u = 2^-24,

where |in| conv |w| is the same convolution of the absolute values. ReLU is 1-Lipschitz and exact,
so it keeps the bound. Integer data: 0 (exact). Padding taps contribute exact zeros either way.

Compulsory traffic: input, weights and bias read once, output written once; work 2 N K H W C R R
flops (the bias and ReLU, 1 / (C R R) of it, are not counted), judged against the fma ceiling.
"""

from __future__ import annotations

import math

import numpy as np

from gpgpu.workloads.axes import Axis
from gpgpu.workloads.common import group_axis
from gpgpu.workloads.spec import Cell, Check, Readout, Traffic, Variant, Workload

U = 2.0**-24
LAYOUTS = ("nchw", "nhwc")
TILES = ("8x8x8", "16x16x8", "16x16x16", "32x32x8", "32x32x16", "64x32x16", "32x64x16", "64x64x16",
         "64x16x16", "128x16x16", "128x32x16", "16x64x16")
BLOCKS = ("1x1", "2x2", "2x4", "4x2", "4x4", "4x8", "8x4", "8x8", "1x8", "2x8", "4x16", "1x16", "2x16", "8x16")
GROUPS = ("8x8", "16x16", "32x8", "16x8", "32x4", "64x1", "32x1", "16x4", "8x4")

AXES = [
    Axis("batch", "count", (2,), minimum=1, maximum=4096, help="N: images in the batch"),
    Axis("channels", "count", (3,), minimum=1, maximum=2048, help="C: input channels"),
    Axis("filters", "count", (8,), minimum=1, maximum=2048, help="K: output channels (filters)"),
    Axis("height", "count", (13,), minimum=1, maximum=4096, help="H: image rows (the output's too: same padding)"),
    Axis("width", "count", (11,), minimum=1, maximum=4096, help="W: image columns"),
    Axis("kernel", "int", (3,), minimum=1, maximum=7, help="R: the filter's side, R x R, odd (same padding)"),
    Axis("activation", "str", ("relu",), choices=("none", "relu"), help="after the bias: none or relu = max(x, 0)"),
    Axis("data", "str", ("normal",), choices=("normal", "integer"), role="data",
         help="normal: input N(0, 1), weights N(0, 1/(C R R)), bias U[-1, 1); integer: small integers (exact)"),
    Axis("layout", "str", ("nchw",), choices=LAYOUTS, role="memory",
         help="nchw: channel planes (N, C, H, W); nhwc: channels interleaved per pixel (N, H, W, C)"),
    group_axis("16x8", GROUPS),
    Axis("per_item", "int", (4,), minimum=1, maximum=16, role="launch",
         help="direct: filters per work-item, each input value loaded once for all of them"),
    Axis("tile", "str", ("32x32x16",), choices=TILES, role="launch",
         help="TMxTNxTK: the GEMM work-group's tile, TM pixels x TN filters, TK taps staged per barrier"),
    Axis("block", "str", ("4x4",), choices=BLOCKS, role="launch",
         help="RxC: outputs per work-item of the GEMM, R pixels (dividing TM) x C filters (dividing TN)"),
    Axis("vector", "int", (4,), minimum=4, maximum=16, role="launch",
         help="lanes of the vectors holding a work-item's C filters (4: float4; 8, 16: OpenCL's wider types)"),
]

GEMM_AXES = ("tile", "block", "vector")
VARIANTS = [
    Variant("direct", "one output pixel and `per_item` filters per work-item, looping over C, R and R, input "
            "and weights from global memory (caches only)", ("group", "per_item")),
    Variant("im2col", "an explicit im2col buffer (N H W x C R R, written by one kernel), then gemm's vec4 "
            "kernel (Warp: its SIMT register-blocked kernel) with the bias and ReLU fused", GEMM_AXES,
            traits=frozenset({"im2col"})),
    Variant("implicit-gemm", "gemm's vec4 tiling with the im2col gather done while loading the input's slab "
            "into local memory: no im2col buffer (Warp: a SIMT register block gathering its loads)", GEMM_AXES,
            traits=frozenset({"implicit"})),
    Variant("library", "NumPy: im2col by stride tricks and float32 BLAS sgemm; JAX: jax.lax.conv_general_dilated "
            "under jit at precision HIGHEST", baseline=True),
]


def gamma(n: int) -> float:
    return n * U / (1.0 - n * U)


def depth(p: dict) -> int:
    """The GEMM depth: taps of one output, C R R."""
    return p["channels"] * p["kernel"] ** 2


def draw_layer(p: dict, rng: np.random.Generator) -> dict[str, np.ndarray]:
    """NCHW input, KCRR weights and bias (the layout is applied by to_layout)."""
    n, c, k, h, w, r = p["batch"], p["channels"], p["filters"], p["height"], p["width"], p["kernel"]
    if p["data"] == "integer":
        x = rng.integers(-3, 4, (n, c, h, w)).astype(np.float32)
        weights = rng.integers(-3, 4, (k, c, r, r)).astype(np.float32)
        bias = rng.integers(-8, 9, k).astype(np.float32)
    else:
        x = rng.standard_normal((n, c, h, w), dtype=np.float32)
        weights = (rng.standard_normal((k, c, r, r)) / math.sqrt(c * r * r)).astype(np.float32)
        bias = rng.uniform(-1.0, 1.0, k).astype(np.float32)
    return {"x": x, "w": weights, "b": bias}


def to_layout(nchw: np.ndarray, layout: str) -> np.ndarray:
    return np.ascontiguousarray(nchw.transpose(0, 2, 3, 1)) if layout == "nhwc" else nchw


def to_nchw(array: np.ndarray, layout: str) -> np.ndarray:
    return array.transpose(0, 3, 1, 2) if layout == "nhwc" else array


def im2col(x: np.ndarray, r: int) -> np.ndarray:
    """(N, C, H, W) -> (N, H W, C R R): each output pixel's taps in (c, r, s) order, zero padded.
    A strided view of the padded input, copied once by the reshape."""
    pad = r // 2
    padded = np.pad(x, ((0, 0), (0, 0), (pad, pad), (pad, pad)))
    windows = np.lib.stride_tricks.sliding_window_view(padded, (r, r), axis=(2, 3))  # N, C, H, W, R, R
    n, c, h, w = x.shape
    return windows.transpose(0, 2, 3, 1, 4, 5).reshape(n, h * w, c * r * r)


def reference_layer(x: np.ndarray, weights: np.ndarray, bias: np.ndarray) -> dict[str, np.ndarray]:
    """float64 pre-activation (N, K, H, W) and its magnitude |x| conv |w| + |b|, an image at a time
    (the im2col matrix of one image is H W x C R R)."""
    n, _, h, w = x.shape
    k, r = weights.shape[0], weights.shape[2]
    w64 = weights.reshape(k, -1).astype(np.float64)
    pre = np.empty((n, k, h, w))
    magnitude = np.empty((n, k, h, w))
    for i in range(n):
        cols = im2col(x[i:i + 1].astype(np.float64), r)[0]
        pre[i] = (cols @ w64.T + bias).T.reshape(k, h, w)
        magnitude[i] = (np.abs(cols) @ np.abs(w64).T + np.abs(bias)).T.reshape(k, h, w)
    return {"pre": pre, "magnitude": magnitude}


def check_output(got: np.ndarray, reference: dict, taps: int, activation: str, exact: bool) -> Check:
    """Every output (NCHW) against gamma_{taps + 1} of its magnitude, or exactly."""
    if got.dtype != np.float32:
        return Check(False, math.inf, math.inf, 0.0, f"stored as {got.dtype}, want float32")
    if not np.all(np.isfinite(got)):
        bad = np.argwhere(~np.isfinite(got))
        return Check(False, math.inf, math.inf, 0.0,
                     f"{len(bad)} non-finite outputs (NaN: never written), first out{list(bad[0])} (NCHW)")
    pre = reference["pre"]
    want = np.maximum(pre, 0.0) if activation == "relu" else pre
    err = np.abs(got.astype(np.float64) - want)
    tol = np.zeros_like(want) if exact else gamma(taps + 1) * reference["magnitude"]
    over = err > tol
    # the most out-of-bound output, or (all within) the largest error
    worst = tuple(int(i) for i in np.unravel_index(int(np.argmax(err - tol if over.any() else err)), err.shape))
    rel = float(np.sqrt((err ** 2).sum() / max(float((want ** 2).sum()), 1e-300)))
    kind = "exact (integer data)" if exact else f"gamma_{taps + 1} (|x| conv |w| + |b|)"
    detail = (f"every output of {'x'.join(map(str, got.shape))} (NCHW), {kind}; worst out{list(worst)}: "
              f"error {err[worst]:.3g} against {tol[worst]:.3g}")
    if over.any():
        detail += f"; {int(over.sum())} outputs out of bound"
    return Check(not over.any(), float(err.max()), rel, float(tol[worst]), detail)


class Conv2dLayer(Workload):
    def make_inputs(self, params: dict, rng: np.random.Generator) -> dict[str, np.ndarray]:
        layer = draw_layer(params, rng)
        return {**layer, "x": to_layout(layer["x"], params["layout"]), "x_nchw": layer["x"]}

    def reference(self, params: dict, inputs: dict) -> dict:
        return reference_layer(inputs["x_nchw"], inputs["w"], inputs["b"])

    def check(self, cell: Cell, inputs: dict, reference: dict, outputs: dict,
              context: dict | None = None) -> Check:
        p = cell.p
        got = np.asarray(outputs["out"])
        shape = (p["batch"], p["filters"], p["height"], p["width"])
        stored = shape if p["layout"] == "nchw" else (shape[0], shape[2], shape[3], shape[1])
        if got.size != math.prod(stored):
            return Check(False, math.inf, math.inf, 0.0, f"shape {got.shape}, want {stored} ({p['layout']})")
        got = to_nchw(got.reshape(stored), p["layout"])
        return check_output(got, reference, depth(p), p["activation"], p["data"] == "integer")

    def traffic(self, cell: Cell) -> Traffic:
        p = cell.p
        n, c, k, h, w, r = p["batch"], p["channels"], p["filters"], p["height"], p["width"], p["kernel"]
        return Traffic(bytes_read=4 * (n * c * h * w + k * c * r * r + k), bytes_written=4 * n * k * h * w,
                       flops=2 * n * k * h * w * c * r * r, kind="fma")

    def invalid(self, cell: Cell) -> str | None:
        from gpgpu.workloads.conv2d_layer.geometry import invalid_launch  # geometry imports this package

        return invalid_launch(cell.variant, cell.p)


WORKLOAD = Conv2dLayer(
    "conv2d-layer",
    "CNN convolution layer: N x C x H x W input, K x C x R x R weights, same padding, bias + ReLU, float32",
    AXES,
    problem_axes=("batch", "channels", "filters", "height", "width", "kernel", "activation", "data", "layout"),
    variants=VARIANTS,
    input_axes=("batch", "channels", "filters", "height", "width", "kernel", "data", "layout"),
    readout=Readout(pivots=("layout", "tile", "block"), table_pivot="layout", contrast="layout"),
    order=75,
)
