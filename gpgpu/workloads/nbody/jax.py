"""nbody baseline: a jitted all-pairs step in float32. The bodies are padded with massless ones to
whole blocks of rows, lax.map walks the blocks (memory bounded: rows x n pairs at a time, 2^18 on a
CPU, 2^24 on a GPU), each block's r, d2, lax.rsqrt and the sum over j fused by XLA as it likes."""

from __future__ import annotations

import math

import numpy as np

from gpgpu.workloads.nbody import DT, EPS2
from gpgpu.workloads.spec import Cell, Launch

PAIRS = {"cpu": 1 << 18, "gpu": 1 << 24}


def _function(n: int, rows: int):
    import jax
    import jax.numpy as jnp

    blocks = math.ceil(n / rows)
    eps2, dt = np.float32(EPS2), np.float32(DT)

    def block(xi, x):
        r = x[None, :, :3] - xi[:, None, :3]
        d2 = eps2 + r[..., 0] * r[..., 0] + r[..., 1] * r[..., 1] + r[..., 2] * r[..., 2]
        inv = jax.lax.rsqrt(d2)
        w = x[None, :, 3] * (inv * inv * inv)
        # HIGHEST: XLA may otherwise contract float32 dots in TF32 on GPUs (10 mantissa bits)
        return jnp.einsum("ij,ijk->ik", w, r, precision=jax.lax.Precision.HIGHEST)

    def step(x, v):
        xi = jnp.pad(x, ((0, blocks * rows - n), (0, 0))).reshape(blocks, rows, 4)
        a = jax.lax.map(lambda b: block(b, x), xi).reshape(blocks * rows, 3)[:n]
        v1 = v.at[:, :3].add(a * dt)
        x1 = x.at[:, :3].add(v1[:, :3] * dt)
        return x1, v1

    return jax.jit(step)


def setup(cell: Cell, device, inputs: dict) -> Launch:
    n = cell.p["n"]
    rows = max(1, min(n, PAIRS.get(device.info.kind, PAIRS["cpu"]) // n))
    fn = _function(n, rows)
    x, v = device.put(inputs["x"]), device.put(inputs["v"])
    box: dict = {}

    def run():
        box["out"] = [a.block_until_ready() for a in fn(x, v)]

    def end_to_end():
        for a in fn(device.put(inputs["x"]), device.put(inputs["v"])):
            np.asarray(a.block_until_ready())

    return Launch(run=run, outputs=lambda: {"x": np.asarray(box["out"][0]), "v": np.asarray(box["out"][1])},
                  end_to_end=end_to_end,
                  launch_shape={"call": "jax.jit(lax.map over row blocks of an all-pairs step)", "rows_per_block": rows,
                                "interactions": n * n},
                  check_context={"serial_chain": n})


IMPLEMENTATIONS = {"library": setup}
