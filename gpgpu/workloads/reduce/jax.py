"""reduce baseline: jitted jnp.sum / jnp.min / jnp.max / jnp.dot."""

from __future__ import annotations

from gpgpu.workloads.reduce.host import as_result
from gpgpu.workloads.spec import Cell, Launch


def _function(op: str):
    import jax
    import jax.numpy as jnp

    calls = {"sum": jnp.sum, "min": jnp.min, "max": jnp.max, "dot": jnp.dot}
    return jax.jit(calls[op])


def setup(cell: Cell, device, inputs: dict) -> Launch:
    op = cell.p["op"]
    fn = _function(op)
    args = [device.put(inputs["x"])] + ([device.put(inputs["y"])] if op == "dot" else [])
    box: dict = {}

    def run():
        box["value"] = fn(*args).block_until_ready()

    def end_to_end():
        fresh = [device.put(inputs["x"])] + ([device.put(inputs["y"])] if op == "dot" else [])
        as_result(fn(*fresh).block_until_ready())

    return Launch(run=run, outputs=lambda: as_result(box["value"]), end_to_end=end_to_end,
                  launch_shape={"call": f"jax.jit(jnp.{op})"}, check_context={"serial_chain": cell.p["n"]})


IMPLEMENTATIONS = {"library": setup}
