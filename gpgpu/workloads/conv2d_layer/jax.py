"""conv2d-layer baseline: jax.jit of jax.lax.conv_general_dilated (stride 1, SAME padding, the
layout's dimension numbers, weights OIHW) plus the bias and ReLU, XLA fusing as it likes.
Precision HIGHEST: on Ampere and later GPUs XLA would otherwise convolve float32 in TF32, which
the float32 check rejects."""

from __future__ import annotations

import numpy as np

from gpgpu.workloads.spec import Cell, Launch


def _function(layout: str, activation: str):
    import jax
    import jax.numpy as jnp

    spec = ("NCHW", "OIHW", "NCHW") if layout == "nchw" else ("NHWC", "OIHW", "NHWC")
    bias_shape = (1, -1, 1, 1) if layout == "nchw" else (1, 1, 1, -1)

    def layer(x, w, b):
        pre = jax.lax.conv_general_dilated(x, w, window_strides=(1, 1), padding="SAME", dimension_numbers=spec,
                                           precision=jax.lax.Precision.HIGHEST) + b.reshape(bias_shape)
        return jnp.maximum(pre, np.float32(0.0)) if activation == "relu" else pre

    return jax.jit(layer)


def setup(cell: Cell, device, inputs: dict) -> Launch:
    fn = _function(cell.p["layout"], cell.p["activation"])
    x, w, b = (device.put(inputs[name]) for name in ("x", "w", "b"))
    box: dict = {}

    def run():
        box["out"] = fn(x, w, b).block_until_ready()

    def end_to_end():
        np.asarray(fn(*(device.put(inputs[name]) for name in ("x", "w", "b"))).block_until_ready())

    return Launch(run=run, outputs=lambda: {"out": np.asarray(box["out"])}, end_to_end=end_to_end,
                  launch_shape={"call": "jax.jit(lax.conv_general_dilated(SAME, precision=HIGHEST) + b, activation)"})


IMPLEMENTATIONS = {"library": setup}
