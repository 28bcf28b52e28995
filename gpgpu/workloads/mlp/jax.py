"""mlp baseline: jax.jit of the forward pass (jnp.dot at precision HIGHEST per layer, ReLU,
jax.nn.softmax), XLA fusing the epilogues as it likes. HIGHEST keeps float32 dots out of TF32
on Ampere and later GPUs."""

from __future__ import annotations

import numpy as np

from gpgpu.workloads.mlp import layer_params
from gpgpu.workloads.spec import Cell, Launch


def _function(count: int):
    import jax
    import jax.numpy as jnp

    def forward(x, *params):
        h = x
        for index in range(count):
            h = jnp.dot(h, params[2 * index].T, precision=jax.lax.Precision.HIGHEST) + params[2 * index + 1]
            if index < count - 1:
                h = jnp.maximum(h, np.float32(0.0))
        return jax.nn.softmax(h, axis=1)

    return jax.jit(forward)


def setup(cell: Cell, device, inputs: dict) -> Launch:
    layers = layer_params(inputs)
    fn = _function(len(layers))
    params = [device.put(a) for pair in layers for a in pair]
    x = device.put(inputs["x"])
    box: dict = {}

    def run():
        box["p"] = fn(x, *params).block_until_ready()

    def end_to_end():
        np.asarray(fn(device.put(inputs["x"]), *params).block_until_ready())

    return Launch(run=run, outputs=lambda: {"p": np.asarray(box["p"])}, end_to_end=end_to_end,
                  launch_shape={"call": "jax.jit(dense + relu x 2, dense, jax.nn.softmax), precision HIGHEST"})


IMPLEMENTATIONS = {"library": setup}
