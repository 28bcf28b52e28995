"""gemm baseline: jax.jit of jnp.dot(x, w.T) + b and the activation, XLA fusing the epilogue as it
likes. Precision HIGHEST: on Ampere and later GPUs XLA would otherwise run float32 dots in TF32
(10 mantissa bits), which the float32 check rejects (jax_default_matmul_precision sets the same
for a whole process). math=tf32 asks for precision DEFAULT instead, XLA's TF32 on an Ampere or
later GPU, reported as its own cells; XLA:CPU computes float32 at every precision, so there the
tf32 cells skip. Half storage: X and W go in as float16 and jnp.dot accumulates in float32
(preferred_element_type), XLA's own mixed-precision GEMM."""

from __future__ import annotations

import numpy as np

from gpgpu.errors import Skip
from gpgpu.workloads.gemm import GELU_C, GELU_CUBIC
from gpgpu.workloads.spec import Cell, Launch


def _function(activation: str, math_mode: str):
    import jax
    import jax.numpy as jnp

    precision = jax.lax.Precision.DEFAULT if math_mode == "tf32" else jax.lax.Precision.HIGHEST

    def layer(x, w, b):
        pre = jnp.dot(x, w.T, precision=precision, preferred_element_type=jnp.float32) + b
        if activation == "relu":
            return jnp.maximum(pre, np.float32(0.0))
        if activation == "gelu":
            inner = np.float32(GELU_C) * (pre + np.float32(GELU_CUBIC) * pre * pre * pre)
            return np.float32(0.5) * pre * (np.float32(1.0) + jnp.tanh(inner))
        return pre

    return jax.jit(layer)


def precision_name(math_mode: str) -> str:
    return "DEFAULT" if math_mode == "tf32" else "HIGHEST"


def setup(cell: Cell, device, inputs: dict) -> Launch:
    math_mode = cell.p.get("math", "fp32")
    if math_mode == "tf32" and device.info.kind == "cpu":
        raise Skip("math=tf32: XLA:CPU computes float32 dots in float32 at every precision (no TF32 on a CPU)")
    fn = _function(cell.p["activation"], math_mode)
    x, w, b = (device.put(inputs[name]) for name in ("x", "w", "b"))
    box: dict = {}

    def run():
        box["out"] = fn(x, w, b).block_until_ready()

    def end_to_end():
        np.asarray(fn(*(device.put(inputs[name]) for name in ("x", "w", "b"))).block_until_ready())

    return Launch(run=run, outputs=lambda: {"out": np.asarray(box["out"])}, end_to_end=end_to_end,
                  launch_shape={"call": f"jax.jit(jnp.dot(x, w.T, precision={precision_name(math_mode)}, "
                                        "preferred_element_type=float32) + b, activation)",
                                "storage": cell.p.get("storage", "fp32"), "math": math_mode})


IMPLEMENTATIONS = {"library": setup}
