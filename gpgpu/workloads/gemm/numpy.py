"""gemm baseline: NumPy's float32 matmul (BLAS sgemm; W^T is a transposed view, so BLAS reads W
as it is stored) into a preallocated output, then the bias and the activation in place, in
float32 (the library's unfused layer)."""

from __future__ import annotations

import numpy as np

from gpgpu.workloads.gemm import GELU_C, GELU_CUBIC
from gpgpu.workloads.spec import Cell, Launch


def activate_in_place(out, activation: str, scratch, xp=np) -> None:
    """relu or the tanh GELU of `out`, in float32, with one scratch array of its shape."""
    if activation == "relu":
        xp.maximum(out, xp.float32(0.0), out=out)
    elif activation == "gelu":
        xp.multiply(out, out, out=scratch)
        scratch *= xp.float32(GELU_CUBIC)
        scratch *= out
        scratch += out
        scratch *= xp.float32(GELU_C)
        xp.tanh(scratch, out=scratch)
        scratch += xp.float32(1.0)
        scratch *= xp.float32(0.5)
        out *= scratch


def layer(x, w, b, out, activation: str, scratch, xp=np) -> None:
    xp.matmul(x, w.T, out=out)
    out += b
    activate_in_place(out, activation, scratch, xp)


def setup(cell: Cell, device, inputs: dict) -> Launch:
    p = cell.p
    x, w, b = inputs["x"], inputs["w"], inputs["b"]
    out = np.full((p["m"], p["n"]), np.nan, np.float32)
    scratch = np.empty_like(out) if p["activation"] == "gelu" else None
    return Launch(run=lambda: layer(x, w, b, out, p["activation"], scratch),
                  outputs=lambda: {"out": out.copy()},
                  launch_shape={"call": "np.matmul(x, w.T, out=out) (BLAS sgemm), then bias and activation in place",
                                "blas": blas_name()})


def blas_name() -> str:
    """The BLAS NumPy links (its sgemm is the baseline), as numpy's build config names it."""
    try:
        config = np.show_config(mode="dicts")
        blas = config["Build Dependencies"]["blas"]
        return f"{blas.get('name', '?')} {blas.get('version', '')}".strip()
    except Exception:  # older NumPy: no dict mode
        return "unknown"


IMPLEMENTATIONS = {"library": setup}
