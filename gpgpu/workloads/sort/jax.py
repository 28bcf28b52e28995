"""sort baseline: jitted JAX. The cell ids (float32, as the kernels), jnp.argsort(stable=True) for
order, bincount + cumsum for cell_start (XLA chooses the sort: a radix or merge sort on CPU, CUB's
radix sort on CUDA); int32 indices, widened to uint32 when read back (untimed)."""

from __future__ import annotations

import numpy as np

from gpgpu.workloads.sort import ORIGIN, inv_cell
from gpgpu.workloads.spec import Cell, Launch


def _function(grid: int):
    import jax
    import jax.numpy as jnp

    origin, scale = np.float32(ORIGIN), inv_cell(grid)

    def build(positions):
        coords = jnp.clip(jnp.floor((positions[:, :3] - origin) * scale), 0, grid - 1).astype(jnp.int32)
        cells = (coords[:, 2] * grid + coords[:, 1]) * grid + coords[:, 0]
        order = jnp.argsort(cells, stable=True)
        counts = jnp.bincount(cells, length=grid ** 3)
        cell_start = jnp.concatenate([jnp.zeros(1, counts.dtype), jnp.cumsum(counts)])
        return order, cell_start

    return jax.jit(build)


def setup(cell: Cell, device, inputs: dict) -> Launch:
    fn, positions = _function(cell.p["grid"]), device.put(inputs["positions"])
    box: dict = {}

    def run():
        order, cell_start = fn(positions)
        box["out"] = (order.block_until_ready(), cell_start.block_until_ready())

    def outputs() -> dict:
        order, cell_start = box["out"]
        return {"order": np.asarray(order).astype(np.uint32), "cell_start": np.asarray(cell_start).astype(np.uint32)}

    def end_to_end():
        order, cell_start = fn(device.put(inputs["positions"]))
        np.asarray(order.block_until_ready()), np.asarray(cell_start.block_until_ready())

    return Launch(run=run, outputs=outputs, end_to_end=end_to_end,
                  launch_shape={"call": "jax.jit(argsort(cells, stable=True); cumsum(bincount(cells)))",
                                "n": cell.p["n"], "cells": cell.p["grid"] ** 3})


IMPLEMENTATIONS = {"library": setup}
