"""gemm peer baseline on CUDA: CuPy's float32 matmul (cuBLAS sgemm) then the bias and activation
in place, numpy.py's layer run by CuPy. CuPy leaves TF32 off unless CUPY_TF32=1 is set; a process
that sets it would fail the float32 check, which says so."""

from __future__ import annotations

import os

from gpgpu.workloads.gemm.numpy import layer
from gpgpu.workloads.spec import Cell, Launch


def setup(cell: Cell, device, inputs: dict) -> Launch:
    cp, p = device.cupy, cell.p
    with cp.cuda.Device(device.index):
        x, w, b = (cp.asarray(inputs[name]) for name in ("x", "w", "b"))
        out = cp.full((p["m"], p["n"]), cp.nan, dtype=cp.float32)
        scratch = cp.empty_like(out) if p["activation"] == "gelu" else None

    def run():
        with cp.cuda.Device(device.index):
            layer(x, w, b, out, p["activation"], scratch, xp=cp)

    def end_to_end():
        with cp.cuda.Device(device.index):
            fresh = [cp.asarray(inputs[name]) for name in ("x", "w", "b")]
            layer(*fresh, out, p["activation"], scratch, xp=cp)
            cp.asnumpy(out)

    return Launch(run=run, outputs=lambda: {"out": cp.asnumpy(out)}, end_to_end=end_to_end,
                  launch_shape={"call": "cupy.matmul(x, w.T, out=out) (cuBLAS sgemm), then bias and activation",
                                "tf32": os.environ.get("CUPY_TF32", "0")})


IMPLEMENTATIONS = {"library": setup}
