"""mlp peer baseline on CUDA: numpy.py's forward pass run by CuPy, cuBLAS sgemm per layer (CuPy's
float32 compute type, TF32 off unless CUPY_TF32=1 is set, which the check's float32 bound would
show), bias and ReLU in place, a float32 softmax."""

from __future__ import annotations

from gpgpu.workloads.mlp import layer_params
from gpgpu.workloads.mlp.numpy import Forward
from gpgpu.workloads.shared.cupy_layer import layer_launch
from gpgpu.workloads.spec import Cell, Launch


def setup(cell: Cell, device, inputs: dict) -> Launch:
    cp = device.cupy
    with cp.cuda.Device(device.index):
        layers = [(cp.asarray(w), cp.asarray(b)) for w, b in layer_params(inputs)]
        forward = Forward(layers, cell.p["batch"], xp=cp)
    return layer_launch(device, forward, inputs["x"], lambda: forward.probs, "p",
                        {"call": "cupy.matmul per layer (cuBLAS sgemm), bias and relu in place, float32 softmax"})


IMPLEMENTATIONS = {"library": setup}
