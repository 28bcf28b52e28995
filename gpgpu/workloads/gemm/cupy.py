"""gemm peer baseline on CUDA: CuPy's float32 matmul (cuBLAS sgemm) then the bias and activation
in place, numpy.py's layer run by CuPy. cuBLAS's compute type for float32 is set for the length of
every call (CuPy's own switch, cupy._core._routines_linalg.set_compute_type; it has no public
one): COMPUTE_TYPE_DEFAULT, plain float32, whatever CUPY_TF32 says, for math=fp32; COMPUTE_TYPE_TF32
for math=tf32, its own cells under their own bound, on compute capability 8.0 and later only.
Half storage widens X and W into float32 copies on the device every run (CuPy's float16 matmul
returns float16), as numpy.py does."""

from __future__ import annotations

import contextlib

import numpy as np

from gpgpu.errors import Skip
from gpgpu.workloads.gemm.numpy import Widened, layer
from gpgpu.workloads.spec import Cell, Launch


def compute_type(cp, index: int, math_mode: str):
    """A context that runs float32 GEMMs with TF32 (math=tf32) or without, restoring the process's
    setting after: cells of other modes share the worker process."""
    from cupy._core import _routines_linalg as linalg

    tf32 = math_mode == "tf32"
    want = getattr(linalg, "COMPUTE_TYPE_TF32", 7) if tf32 else getattr(linalg, "COMPUTE_TYPE_DEFAULT", 1)
    if math_mode == "tf32" and int(cp.cuda.Device(index).compute_capability) < 80:
        raise Skip("math=tf32: TF32 tensor cores need compute capability 8.0 or later")

    @contextlib.contextmanager
    def scope():
        before = linalg.get_compute_type(np.float32)
        linalg.set_compute_type(np.float32, want)
        try:
            yield
        finally:
            linalg.set_compute_type(np.float32, before)

    return scope


def setup(cell: Cell, device, inputs: dict) -> Launch:
    cp, p = device.cupy, cell.p
    math_mode = p.get("math", "fp32")
    mode = compute_type(cp, device.index, math_mode)
    with cp.cuda.Device(device.index):
        x, w, b = (cp.asarray(inputs[name]) for name in ("x", "w", "b"))
        x, w = Widened(x, cp), Widened(w, cp)
        out = cp.full((p["m"], p["n"]), cp.nan, dtype=cp.float32)
        scratch = cp.empty_like(out) if p["activation"] == "gelu" else None

    def run():
        with cp.cuda.Device(device.index), mode():
            layer(x, w, b, out, p["activation"], scratch, xp=cp)

    def end_to_end():
        with cp.cuda.Device(device.index), mode():
            fresh = [cp.asarray(inputs[name]) for name in ("x", "w", "b")]
            layer(Widened(fresh[0], cp), Widened(fresh[1], cp), fresh[2], out, p["activation"], scratch, xp=cp)
            cp.asnumpy(out)

    return Launch(run=run, outputs=lambda: {"out": cp.asnumpy(out)}, end_to_end=end_to_end,
                  launch_shape={"call": f"cupy.matmul(x, w.T, out=out) (cuBLAS, {math_mode} compute type), then "
                                        "bias and activation",
                                "storage": p.get("storage", "fp32"), "math": math_mode})


IMPLEMENTATIONS = {"library": setup}
