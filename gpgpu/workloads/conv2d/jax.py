"""conv2d baseline: jitted jax, edge-padded input then a 'valid' jax.scipy.signal.correlate at
Precision.HIGHEST (the default lets GPUs multiply in TF32, 10 mantissa bits: outside float32's
tolerance)."""

from __future__ import annotations

import numpy as np

from gpgpu.workloads.spec import Cell, Launch


def _function(radius: int):
    import jax
    import jax.numpy as jnp
    from jax.scipy.signal import correlate

    def conv2d(image, mask):
        padded = jnp.pad(image, radius, mode="edge")
        return correlate(padded, mask, mode="valid", method="direct", precision=jax.lax.Precision.HIGHEST)

    return jax.jit(conv2d)


def setup(cell: Cell, device, inputs: dict) -> Launch:
    fn = _function(inputs["mask"].shape[0] // 2)
    image, mask = device.put(inputs["image"]), device.put(inputs["mask"])
    box: dict = {}

    def run():
        box["image"] = fn(image, mask).block_until_ready()

    def end_to_end():
        np.asarray(fn(device.put(inputs["image"]), mask).block_until_ready())

    return Launch(run=run, outputs=lambda: {"image": np.asarray(box["image"])}, end_to_end=end_to_end,
                  launch_shape={"call": "jax.jit(pad edge + correlate valid, HIGHEST)"})


IMPLEMENTATIONS = {"library": setup}
