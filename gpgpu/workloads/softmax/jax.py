"""softmax baseline: jax.nn.softmax over axis 1 under jax.jit (XLA fuses the max, exp, sum and
divide as it likes)."""

from __future__ import annotations

import numpy as np

from gpgpu.workloads.spec import Cell, Launch


def _function():
    import jax

    return jax.jit(lambda x: jax.nn.softmax(x, axis=1))


def setup(cell: Cell, device, inputs: dict) -> Launch:
    fn, x = _function(), device.put(inputs["x"])
    box: dict = {}

    def run():
        box["y"] = fn(x).block_until_ready()

    def end_to_end():
        np.asarray(fn(device.put(inputs["x"])).block_until_ready())

    return Launch(run=run, outputs=lambda: {"y": np.asarray(box["y"])}, end_to_end=end_to_end,
                  launch_shape={"call": "jax.jit(jax.nn.softmax(x, axis=1))"},
                  check_context={"serial_chain": cell.p["cols"]})


IMPLEMENTATIONS = {"library": setup}
