"""conv2d-layer baseline: NumPy im2col by stride tricks (a strided window view of the zero-padded
input, copied once into a preallocated (N H W, C R R) matrix), float32 BLAS sgemm against the
weights matrix, then the bias and ReLU in place; nchw copies the (N H W, K) rows into channel
planes at the end (part of the timed layer, as the library's layout costs it). The layer is
written once for any NumPy-like module (`xp`, its window view by as_strided, which CuPy has too):
cupy.py runs the same one on cuBLAS."""

from __future__ import annotations

import numpy as np

from gpgpu.workloads.conv2d_layer.geometry import shape_of, weights_matrix
from gpgpu.workloads.spec import Cell, Launch


def windows_of(xp, padded, s):
    """The R x R windows of every output pixel as a strided view, (N, H, W) then the taps in the
    weights matrix's order: (r, s, c) for nhwc, (c, r, s) for nchw."""
    as_strided = xp.lib.stride_tricks.as_strided
    if s.nhwc:
        sn, sh, sw, sc = padded.strides
        return as_strided(padded, (s.n, s.h, s.w, s.r, s.r, s.c), (sn, sh, sw, sh, sw, sc))
    sn, sc, sh, sw = padded.strides
    return as_strided(padded, (s.n, s.h, s.w, s.c, s.r, s.r), (sn, sh, sw, sc, sh, sw))


class Im2colLayer:
    """The im2col layer over preallocated buffers of `xp` (numpy or cupy); call with x of xp."""

    def __init__(self, s, w, b, xp=np):
        self.s, self.xp, self.w, self.b = s, xp, w, b
        pad = s.pad
        if s.nhwc:
            self.padded = xp.zeros((s.n, s.h + 2 * pad, s.w + 2 * pad, s.c), xp.float32)
            self.interior = self.padded[:, pad:pad + s.h, pad:pad + s.w, :]
        else:
            self.padded = xp.zeros((s.n, s.c, s.h + 2 * pad, s.w + 2 * pad), xp.float32)
            self.interior = self.padded[:, :, pad:pad + s.h, pad:pad + s.w]
        self.windows = windows_of(xp, self.padded, s)
        self.cols = xp.empty(self.windows.shape, xp.float32)
        self.rows = xp.empty((s.pixels, s.k), xp.float32)
        self.out = (self.rows.reshape(s.n, s.h, s.w, s.k) if s.nhwc
                    else xp.full((s.n, s.k, s.h, s.w), xp.nan, xp.float32))

    def __call__(self, x) -> None:
        xp, s, rows = self.xp, self.s, self.rows
        xp.copyto(self.interior, x)  # the padding stays zero
        xp.copyto(self.cols, self.windows)
        xp.matmul(self.cols.reshape(s.pixels, s.taps), self.w.T, out=rows)
        xp.add(rows, self.b, out=rows)
        if s.activation == "relu":
            xp.maximum(rows, xp.float32(0.0), out=rows)
        if not s.nhwc:
            xp.copyto(self.out, rows.reshape(s.n, s.h * s.w, s.k).transpose(0, 2, 1).reshape(self.out.shape))


def setup(cell: Cell, device, inputs: dict) -> Launch:
    s = shape_of(cell.p)
    layer = Im2colLayer(s, weights_matrix(inputs["w"], s.nhwc), inputs["b"])
    x = inputs["x"]
    return Launch(run=lambda: layer(x), outputs=lambda: {"out": layer.out.copy()},
                  launch_shape={"call": "as_strided im2col, np.matmul (BLAS sgemm), bias and relu in place",
                                "im2col_bytes": layer.cols.nbytes})


IMPLEMENTATIONS = {"library": setup}
