"""mlp baseline: the float32 forward pass in NumPy, BLAS sgemm per layer into preallocated
activations, bias and ReLU in place, then a float32 softmax (max subtracted). The pass is written
once for any NumPy-like module (`xp`): cupy.py runs the same one on cuBLAS."""

from __future__ import annotations

import numpy as np

from gpgpu.workloads.mlp import layer_params
from gpgpu.workloads.spec import Cell, Launch


class Forward:
    """The forward pass over preallocated buffers of `xp` (numpy or cupy): layers is
    [(W, b), ...] as arrays of xp, called with the batch x (batch, 784) of xp."""

    def __init__(self, layers: list, batch: int, xp=np):
        self.layers, self.xp = layers, xp
        self.acts = [xp.empty((batch, w.shape[0]), xp.float32) for w, _ in layers]
        self.row_max = xp.empty((batch, 1), xp.float32)
        self.probs = xp.full(self.acts[-1].shape, xp.nan, xp.float32)

    def __call__(self, x) -> None:
        xp, source = self.xp, x
        for index, ((w, b), out) in enumerate(zip(self.layers, self.acts)):
            xp.matmul(source, w.T, out=out)
            xp.add(out, b, out=out)
            if index < len(self.layers) - 1:
                xp.maximum(out, xp.float32(0.0), out=out)
            source = out
        xp.max(source, axis=1, keepdims=True, out=self.row_max)
        xp.subtract(source, self.row_max, out=self.probs)
        xp.exp(self.probs, out=self.probs)
        xp.divide(self.probs, self.probs.sum(axis=1, keepdims=True), out=self.probs)


def setup(cell: Cell, device, inputs: dict) -> Launch:
    forward = Forward(layer_params(inputs), cell.p["batch"])
    x = inputs["x"]
    return Launch(run=lambda: forward(x), outputs=lambda: {"p": forward.probs.copy()},
                  launch_shape={"call": "np.matmul per layer (BLAS sgemm), bias and relu in place, float32 softmax"})


IMPLEMENTATIONS = {"library": setup}
