"""gemm baseline: jax.jit of jnp.dot(x, w.T) + b and the activation, XLA fusing the epilogue as it
likes. Precision HIGHEST: on Ampere and later GPUs XLA would otherwise run float32 dots in TF32
(10 mantissa bits), which the float32 check rejects (jax_default_matmul_precision sets the same
for a whole process)."""

from __future__ import annotations

import numpy as np

from gpgpu.workloads.gemm import GELU_C, GELU_CUBIC
from gpgpu.workloads.spec import Cell, Launch


def _function(activation: str):
    import jax
    import jax.numpy as jnp

    def layer(x, w, b):
        pre = jnp.dot(x, w.T, precision=jax.lax.Precision.HIGHEST) + b
        if activation == "relu":
            return jnp.maximum(pre, np.float32(0.0))
        if activation == "gelu":
            inner = np.float32(GELU_C) * (pre + np.float32(GELU_CUBIC) * pre * pre * pre)
            return np.float32(0.5) * pre * (np.float32(1.0) + jnp.tanh(inner))
        return pre

    return jax.jit(layer)


def setup(cell: Cell, device, inputs: dict) -> Launch:
    fn = _function(cell.p["activation"])
    x, w, b = (device.put(inputs[name]) for name in ("x", "w", "b"))
    box: dict = {}

    def run():
        box["out"] = fn(x, w, b).block_until_ready()

    def end_to_end():
        np.asarray(fn(*(device.put(inputs[name]) for name in ("x", "w", "b"))).block_until_ready())

    return Launch(run=run, outputs=lambda: {"out": np.asarray(box["out"])}, end_to_end=end_to_end,
                  launch_shape={"call": "jax.jit(jnp.dot(x, w.T, precision=HIGHEST) + b, activation)"})


IMPLEMENTATIONS = {"library": setup}
