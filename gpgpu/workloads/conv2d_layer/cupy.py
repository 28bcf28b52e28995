"""conv2d-layer peer baseline on CUDA: numpy.py's im2col layer run by CuPy (as_strided windows
copied into the im2col matrix on the device, cuBLAS sgemm with CuPy's float32 compute type, bias
and ReLU in place). jax's lax.conv (cuDNN at precision HIGHEST) is the other baseline there."""

from __future__ import annotations

from gpgpu.workloads.conv2d_layer.geometry import shape_of, weights_matrix
from gpgpu.workloads.conv2d_layer.numpy import Im2colLayer
from gpgpu.workloads.shared.cupy_layer import layer_launch
from gpgpu.workloads.spec import Cell, Launch


def setup(cell: Cell, device, inputs: dict) -> Launch:
    cp, s = device.cupy, shape_of(cell.p)
    with cp.cuda.Device(device.index):
        layer = Im2colLayer(s, cp.asarray(weights_matrix(inputs["w"], s.nhwc)), cp.asarray(inputs["b"]), xp=cp)
    return layer_launch(device, layer, inputs["x"], lambda: layer.out, "out",
                        {"call": "as_strided im2col, cupy.matmul (cuBLAS sgemm), bias and relu in place",
                         "im2col_bytes": layer.cols.nbytes})


IMPLEMENTATIONS = {"library": setup}
