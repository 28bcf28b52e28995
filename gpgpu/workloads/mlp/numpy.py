"""mlp baseline: the float32 forward pass in NumPy, BLAS sgemm per layer into preallocated
activations, bias and ReLU in place, then a float32 softmax (max subtracted)."""

from __future__ import annotations

import numpy as np

from gpgpu.workloads.mlp import layer_params
from gpgpu.workloads.spec import Cell, Launch


def setup(cell: Cell, device, inputs: dict) -> Launch:
    layers = layer_params(inputs)
    x, batch = inputs["x"], cell.p["batch"]
    acts = [np.empty((batch, w.shape[0]), np.float32) for w, _ in layers]
    row_max = np.empty((batch, 1), np.float32)
    probs = np.full_like(acts[-1], np.nan)

    def run() -> None:
        source = x
        for index, ((w, b), out) in enumerate(zip(layers, acts)):
            np.matmul(source, w.T, out=out)
            np.add(out, b, out=out)
            if index < len(layers) - 1:
                np.maximum(out, np.float32(0.0), out=out)
            source = out
        np.max(source, axis=1, keepdims=True, out=row_max)
        np.subtract(source, row_max, out=probs)
        np.exp(probs, out=probs)
        np.divide(probs, probs.sum(axis=1, keepdims=True), out=probs)

    return Launch(run=run, outputs=lambda: {"p": probs.copy()},
                  launch_shape={"call": "np.matmul per layer (BLAS sgemm), bias and relu in place, float32 softmax"})


IMPLEMENTATIONS = {"library": setup}
