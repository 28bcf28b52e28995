"""conv2d-layer baseline: NumPy im2col by stride tricks (a strided window view of the zero-padded
input, copied once into a preallocated (N H W, C R R) matrix), float32 BLAS sgemm against the
weights matrix, then the bias and ReLU in place; nchw copies the (N H W, K) rows into channel
planes at the end (part of the timed layer, as the library's layout costs it)."""

from __future__ import annotations

import numpy as np

from gpgpu.workloads.conv2d_layer.geometry import shape_of, weights_matrix
from gpgpu.workloads.spec import Cell, Launch


def setup(cell: Cell, device, inputs: dict) -> Launch:
    s = shape_of(cell.p)
    x, b = inputs["x"], inputs["b"]
    w = weights_matrix(inputs["w"], s.nhwc)
    pad = s.pad
    if s.nhwc:
        padded = np.zeros((s.n, s.h + 2 * pad, s.w + 2 * pad, s.c), np.float32)
        interior = padded[:, pad:pad + s.h, pad:pad + s.w, :]
        # (N, H, W, C, R, S) -> taps (r, s, c), the order of the weights matrix
        windows = np.lib.stride_tricks.sliding_window_view(padded, (s.r, s.r), axis=(1, 2)).transpose(0, 1, 2, 4, 5, 3)
    else:
        padded = np.zeros((s.n, s.c, s.h + 2 * pad, s.w + 2 * pad), np.float32)
        interior = padded[:, :, pad:pad + s.h, pad:pad + s.w]
        # (N, C, H, W, R, S) -> (N, H, W, C, R, S): taps (c, r, s)
        windows = np.lib.stride_tricks.sliding_window_view(padded, (s.r, s.r), axis=(2, 3)).transpose(0, 2, 3, 1, 4, 5)
    cols = np.empty((s.n, s.h, s.w) + windows.shape[3:], np.float32)
    rows = np.empty((s.pixels, s.k), np.float32)
    out = np.full((s.n, s.k, s.h, s.w), np.nan, np.float32) if not s.nhwc else rows.reshape(s.n, s.h, s.w, s.k)

    def run() -> None:
        np.copyto(interior, x)  # the padding stays zero
        np.copyto(cols, windows)
        np.matmul(cols.reshape(s.pixels, s.taps), w.T, out=rows)
        np.add(rows, b, out=rows)
        if s.activation == "relu":
            np.maximum(rows, np.float32(0.0), out=rows)
        if not s.nhwc:
            np.copyto(out, rows.reshape(s.n, s.h * s.w, s.k).transpose(0, 2, 1).reshape(out.shape))

    return Launch(run=run, outputs=lambda: {"out": out.copy()},
                  launch_shape={"call": "sliding_window_view im2col, np.matmul (BLAS sgemm), bias and relu in place",
                                "im2col_bytes": cols.nbytes})


IMPLEMENTATIONS = {"library": setup}
