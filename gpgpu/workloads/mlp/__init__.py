"""`mlp`: a real model end to end, the inference of a 64 -> 128 -> 64 -> 10 multilayer perceptron
(ReLU hidden layers, softmax output) trained at setup on scikit-learn's digits (gpgpu/workloads/mlp/
model.py: seeded, NumPy, cached per process; held-out accuracy reported with every check):

    h1 = relu(x W1^T + b1),  h2 = relu(h1 W2^T + b2),  p = softmax(h2 W3^T + b3)

Each API runs its own layers: gemm's kernels (kernels/gemm/, the bias and ReLU fused into the
store; naive or the vec4 register-blocked tiling) for the three dense layers and softmax's kernels
(kernels/softmax/, three-pass, a work-item per row) for the output, chained by thin host code of
this workload's own (gpgpu/workloads/shared/gemm_tiles gives the gemm kernels' geometry).

Axis `batch`: images per call, 1 .. 4096, rows of the held-out split drawn in a seeded order and
repeated to reach the batch. Latency at batch 1, throughput (images/s, Workload.work) at 4096.

Reference: the same float32 weights in float64, and a bound carried through the layers. With
u = 2^-24, gamma_n = n u / (1 - n u), and e the elementwise bound on a layer's input error (0 for
the pixels, exact in float32), a dense layer of depth K gives (Higham 3.5; ReLU is 1-Lipschitz)

    e' = (1 + gamma_{K+1}) |W| e + gamma_{K+1} (|W| |h| + |b|)

on its outputs (|h| the float64 input). With D = max_j e_j over a row's logits, every softmax
output moves by at most p_i (exp(2 D) - 1), and its own evaluation adds (as softmax's bound, at the
widest exp of any API: GLSL's 3 + 2|x| ulp, ten-term sums) p_i u (5 |t_i| + 5 sum_j p_j |t_j| + 28)
with t_i = z_i - max z, plus 2^-125 for subnormal terms:

    |p'_i - p_i| <= p_i (exp(2 D) - 1) + p_i u (5 |t_i| + 5 sum_j p_j |t_j| + 28) + 2^-125.

The predictions (argmax) must equal the float64 model's on every row; where a row's top two
logits are more than 2 D apart no rounding can swap them, and the check reports the narrowest
margin beside D.

Compulsory traffic: the batch's pixels, every weight and bias read once, the probabilities written
once; 2 B (64 x 128 + 128 x 64 + 64 x 10) flops of products, judged against the fma ceiling.
"""

from __future__ import annotations

import math

import numpy as np

from gpgpu.workloads.axes import Axis
from gpgpu.workloads.common import group_axis
from gpgpu.workloads.spec import Cell, Check, Readout, Traffic, Variant, Work, Workload

U = 2.0**-24
FLOOR = 2.0**-125
SOFTMAX_PER_ARG, SOFTMAX_CONSTANT = 5, 28  # in u: see the module docstring
TILES = ("8x32x16", "16x32x16", "32x32x16", "8x64x16", "16x64x16", "32x64x16", "64x64x16", "4x32x16", "1x64x16")
BLOCKS = ("1x4", "2x4", "4x4", "1x8", "2x8", "4x8", "1x16", "1x2", "1x1")
GROUPS = ("32x4", "64x1", "32x2", "16x4", "16x16", "8x8", "128x1")

AXES = [
    Axis("batch", "count", (64,), minimum=1, maximum=4096, help="images per inference call"),
    group_axis("32x4", GROUPS),
    Axis("tile", "str", ("16x32x16",), choices=TILES, role="launch",
         help="TMxTNxTK: the gemm work-group's tile, TM images x TN features, TK inputs staged per barrier"),
    Axis("block", "str", ("2x4",), choices=BLOCKS, role="launch",
         help="RxC: outputs per work-item, R images (dividing TM) x C features (dividing TN)"),
    Axis("vector", "int", (4,), minimum=4, maximum=16, role="launch",
         help="lanes of the vectors holding a work-item's C features (4: float4; 8, 16: OpenCL's wider types)"),
]

VARIANTS = [
    Variant("naive", "gemm's naive kernel per layer (one output per work-item, bias and ReLU fused), then "
            "softmax's three-pass kernel, a work-item per row", ("group",)),
    Variant("blocked", "gemm's register-blocked tiling per layer (OpenCL and GLSL: the vec4 kernel; Warp: the SIMT "
            "register block), bias and ReLU fused, then softmax's kernel", ("tile", "block", "vector"),
            traits=frozenset({"blocked"})),
    Variant("library", "float32 forward pass of the library: NumPy (BLAS sgemm per layer), jax.jit at precision "
            "HIGHEST with jax.nn.softmax", baseline=True),
]


def gamma(n: int) -> float:
    return n * U / (1.0 - n * U)


def layer_params(inputs: dict) -> list[tuple[np.ndarray, np.ndarray]]:
    """(W, b) of each layer, float32, in order."""
    count = sum(1 for name in inputs if name.startswith("w"))
    return [(inputs[f"w{i}"], inputs[f"b{i}"]) for i in range(1, count + 1)]


def propagate(x: np.ndarray, layers: list[tuple[np.ndarray, np.ndarray]]) -> tuple[np.ndarray, np.ndarray]:
    """float64 logits and the bound on each logit's error (the module docstring's recurrence)."""
    h, err = x.astype(np.float64), np.zeros(x.shape)
    for index, (w, b) in enumerate(layers):
        w64, b64 = w.astype(np.float64), b.astype(np.float64)
        g = gamma(w.shape[1] + 1)
        pre = h @ w64.T + b64
        err = (1 + g) * err @ np.abs(w64).T + g * (np.abs(h) @ np.abs(w64).T + np.abs(b64))
        h = np.maximum(pre, 0.0) if index < len(layers) - 1 else pre
    return h, err


def softmax64(z: np.ndarray) -> np.ndarray:
    e = np.exp(z - z.max(axis=1, keepdims=True))
    return e / e.sum(axis=1, keepdims=True)


def probability_bound(p: np.ndarray, logits: np.ndarray, logit_err: np.ndarray) -> np.ndarray:
    t = np.abs(logits - logits.max(axis=1, keepdims=True))
    spread = (p * t).sum(axis=1, keepdims=True)
    moved = p * np.expm1(2.0 * logit_err.max(axis=1, keepdims=True))
    return moved + p * U * (SOFTMAX_PER_ARG * (t + spread) + SOFTMAX_CONSTANT) + FLOOR


def top_two_margin(logits: np.ndarray) -> np.ndarray:
    part = np.sort(logits, axis=1)
    return part[:, -1] - part[:, -2]


class Mlp(Workload):
    def make_inputs(self, params: dict, rng: np.random.Generator) -> dict[str, np.ndarray]:
        from gpgpu.workloads.mlp.model import trained

        model = trained()
        rows = np.resize(rng.permutation(len(model.test_y)), params["batch"])
        return {"x": np.ascontiguousarray(model.test_x[rows]), "labels": model.test_y[rows], **model.parameters()}

    def reference(self, params: dict, inputs: dict) -> dict:
        from gpgpu.workloads.mlp.model import trained

        logits, err = propagate(inputs["x"], layer_params(inputs))
        p = softmax64(logits)
        return {"p": p, "tol": probability_bound(p, logits, err), "predicted": logits.argmax(axis=1),
                "margin": top_two_margin(logits), "logit_err": err.max(axis=1), "accuracy": trained().accuracy}

    def check(self, cell: Cell, inputs: dict, reference: dict, outputs: dict,
              context: dict | None = None) -> Check:
        return check_probabilities(np.asarray(outputs["p"]), inputs["labels"], reference)

    def traffic(self, cell: Cell) -> Traffic:
        from gpgpu.workloads.mlp.model import SIZES

        batch = cell.p["batch"]
        weights = sum(a * b + b for a, b in zip(SIZES[:-1], SIZES[1:]))
        products = sum(a * b for a, b in zip(SIZES[:-1], SIZES[1:]))
        return Traffic(bytes_read=4 * (batch * SIZES[0] + weights), bytes_written=4 * batch * SIZES[-1],
                       flops=2 * batch * products, kind="fma")

    def work(self, cell: Cell) -> Work:
        return Work(cell.p["batch"], "images")


def check_probabilities(got: np.ndarray, labels: np.ndarray, reference: dict) -> Check:
    want, tol = reference["p"], reference["tol"]
    if got.shape != want.shape or got.dtype != np.float32:
        return Check(False, math.inf, math.inf, 0.0, f"got {got.dtype} {got.shape}, want float32 {want.shape}")
    if not np.all(np.isfinite(got)):
        return Check(False, math.inf, math.inf, 0.0, f"non-finite probabilities at rows "
                     f"{sorted(set(np.argwhere(~np.isfinite(got))[:, 0].tolist()))[:5]} (NaN: never written)")
    err = np.abs(got.astype(np.float64) - want)
    over = err > tol
    worst = np.unravel_index(int(np.argmax(err / tol)), err.shape)
    predicted = got.argmax(axis=1)
    differ = np.flatnonzero(predicted != reference["predicted"])
    right = float((predicted == labels).mean())
    rel = float(np.sqrt((err ** 2).sum() / (want ** 2).sum()))
    detail = (f"held-out accuracy {100 * reference['accuracy']:.1f}% (float64 model); this batch of {len(labels)}: "
              f"{100 * right:.1f}% right, argmax {'identical on every row' if not len(differ) else 'differs'}; "
              f"narrowest top-two logit margin {reference['margin'].min():.3g} against 2 D <= "
              f"{2 * reference['logit_err'].max():.3g}; worst p[{worst[0]}, {worst[1]}]: error {err[worst]:.3g} "
              f"against {tol[worst]:.3g}")
    if len(differ):
        detail += f"; predictions differ on {len(differ)} rows, first {differ[0]}"
    if over.any():
        detail += f"; {int(over.sum())} probabilities out of bound"
    return Check(not over.any() and not len(differ), float(err.max()), rel, float(tol[worst]), detail)


WORKLOAD = Mlp(
    "mlp",
    "MLP inference 64-128-64-10 (ReLU, softmax) trained on scikit-learn's digits: gemm and softmax kernels chained",
    AXES,
    problem_axes=("batch",),
    variants=VARIANTS,
    input_axes=("batch",),
    readout=Readout(pivots=("tile", "block"), table_pivot="tile", headline="work"),
    order=85,
)
