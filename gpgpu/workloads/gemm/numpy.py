"""gemm baseline: NumPy's float32 matmul (BLAS sgemm; W^T is a transposed view, so BLAS reads W
as it is stored) into a preallocated output, then the bias and the activation in place, in
float32 (the library's unfused layer). BLAS has no half-input GEMM: with fp16 storage each run
first widens X and W into preallocated float32 copies (what a caller of the library must do; the
conversion is part of the time), then runs the same sgemm."""

from __future__ import annotations

import numpy as np

from gpgpu.errors import Skip
from gpgpu.workloads.gemm import GELU_C, GELU_CUBIC
from gpgpu.workloads.spec import Cell, Launch

NO_TF32 = ("math=tf32: NumPy's BLAS has no TF32 mode (a CPU has no tensor cores); "
           "the tf32 cells run on cupy and jax on an Ampere or later GPU")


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


class Widened:
    """X or W as float32 for the library's sgemm: the array itself, or (half storage) a
    preallocated float32 copy refreshed on every call, so the conversion is timed."""

    def __init__(self, stored, xp=np):
        self.stored, self.xp = stored, xp
        self.copy = None if stored.dtype == xp.float32 else xp.empty(stored.shape, xp.float32)

    def __call__(self):
        if self.copy is None:
            return self.stored
        self.copy[...] = self.stored
        return self.copy


def layer(x, w, b, out, activation: str, scratch, xp=np) -> None:
    """act(x @ w.T + b) into out; x and w are arrays or Widened (half storage)."""
    x, w = (v() if isinstance(v, Widened) else v for v in (x, w))
    xp.matmul(x, w.T, out=out)
    out += b
    activate_in_place(out, activation, scratch, xp)


def setup(cell: Cell, device, inputs: dict) -> Launch:
    p = cell.p
    if p.get("math", "fp32") == "tf32":
        raise Skip(NO_TF32)
    x, w, b = Widened(inputs["x"]), Widened(inputs["w"]), inputs["b"]
    out = np.full((p["m"], p["n"]), np.nan, np.float32)
    scratch = np.empty_like(out) if p["activation"] == "gelu" else None
    call = "np.matmul(x, w.T, out=out) (BLAS sgemm), then bias and activation in place"
    if x.copy is not None:
        call = "x and w widened from float16 into float32 copies, then " + call
    return Launch(run=lambda: layer(x, w, b, out, p["activation"], scratch),
                  outputs=lambda: {"out": out.copy()},
                  launch_shape={"call": call, "blas": blas_name()})


def blas_name() -> str:
    """The BLAS NumPy links (its sgemm is the baseline), as numpy's build config names it."""
    try:
        config = np.show_config(mode="dicts")
        blas = config["Build Dependencies"]["blas"]
        return f"{blas.get('name', '?')} {blas.get('version', '')}".strip()
    except Exception:  # older NumPy: no dict mode
        return "unknown"


IMPLEMENTATIONS = {"library": setup}
