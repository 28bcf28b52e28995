"""blur baseline: jitted jax, edge-padded input then 'valid' row and column convolutions."""

from __future__ import annotations

import numpy as np

from gpgpu.workloads.spec import Cell, Launch


def _function(radius: int, channels: int, uint8: bool):
    """jitted blur of one (h, w) or (h, w, 4) image; uint8 in, float32 math, uint8 out (rounded)."""
    import jax
    import jax.numpy as jnp
    from jax.scipy.signal import convolve

    pad = ((radius, radius), (radius, radius)) + (((0, 0),) if channels > 1 else ())
    tail = (None,) if channels > 1 else ()

    def blur(image, weights):
        padded = jnp.pad(image.astype(jnp.float32), pad, mode="edge")
        rows = convolve(padded, weights[(None, slice(None)) + tail], mode="valid")  # symmetric: no flip issue
        out = convolve(rows, weights[(slice(None), None) + tail], mode="valid")
        return jnp.clip(jnp.rint(out), 0, 255).astype(jnp.uint8) if uint8 else out

    return jax.jit(blur)


def setup(cell: Cell, device, inputs: dict) -> Launch:
    stored = inputs["image"]
    fn = _function(cell.p["radius"], 1 if stored.ndim == 2 else stored.shape[2], stored.dtype == np.uint8)
    image, weights = device.put(inputs["image"]), device.put(inputs["weights"])
    box: dict = {}

    def run():
        box["image"] = fn(image, weights).block_until_ready()

    def end_to_end():
        np.asarray(fn(device.put(inputs["image"]), weights).block_until_ready())

    return Launch(run=run, outputs=lambda: {"image": np.asarray(box["image"])}, end_to_end=end_to_end,
                  launch_shape={"call": "jax.jit(pad edge + convolve valid)"})


IMPLEMENTATIONS = {"library": setup}
