"""blur baseline: jitted jax, edge-padded input then 'valid' row and column convolutions."""

from __future__ import annotations

import numpy as np

from gpgpu.workloads.blur import serial_chain
from gpgpu.workloads.reduce.host import require_host_memory
from gpgpu.workloads.spec import Cell, Launch


def _function(radius: int):
    import jax
    import jax.numpy as jnp
    from jax.scipy.signal import convolve

    def blur(image, weights):
        padded = jnp.pad(image, radius, mode="edge")
        rows = convolve(padded, weights[None, :], mode="valid")  # symmetric weights: no flip issue
        return convolve(rows, weights[:, None], mode="valid")

    return jax.jit(blur)


def setup(cell: Cell, device, inputs: dict) -> Launch:
    require_host_memory(cell, device)
    fn = _function(cell.p["radius"])
    image, weights = device.put(inputs["image"]), device.put(inputs["weights"])
    box: dict = {}

    def run():
        box["image"] = fn(image, weights).block_until_ready()

    def end_to_end():
        np.asarray(fn(device.put(inputs["image"]), weights).block_until_ready())

    return Launch(run=run, outputs=lambda: {"image": np.asarray(box["image"])}, end_to_end=end_to_end,
                  launch_shape={"call": "jax.jit(pad edge + convolve valid)", "serial_chain": serial_chain(cell)})


IMPLEMENTATIONS = {"library": setup}
