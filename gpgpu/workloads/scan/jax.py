"""scan baseline: jitted jnp.cumsum, made exclusive by a shift (XLA chooses the scan's order)."""

from __future__ import annotations

import numpy as np

from gpgpu.workloads.spec import Cell, Launch


def _function():
    import jax
    import jax.numpy as jnp

    def exclusive(x):
        return jnp.concatenate([jnp.zeros(1, x.dtype), jnp.cumsum(x[:-1], dtype=x.dtype)])

    return jax.jit(exclusive)


def setup(cell: Cell, device, inputs: dict) -> Launch:
    fn, x = _function(), device.put(inputs["x"])
    box: dict = {}

    def run():
        box["out"] = fn(x).block_until_ready()

    def end_to_end():
        np.asarray(fn(device.put(inputs["x"])).block_until_ready())

    return Launch(run=run, outputs=lambda: {"out": np.asarray(box["out"])}, end_to_end=end_to_end,
                  launch_shape={"call": "jax.jit(concatenate([0], jnp.cumsum(x[:-1])))"},
                  check_context={"serial_chain": cell.p["n"]})


IMPLEMENTATIONS = {"library": setup}
