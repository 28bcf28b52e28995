"""mlp in NVIDIA Warp: gemm's SIMT kernels (kernels/gemm/gemm_warp.py: naive, or the register-blocked
one; bias and ReLU fused) per dense layer and softmax's work-item-per-row kernel
(kernels/softmax/softmax_warp.py), launched in order. Warp runs a CPU kernel on one thread: the
launch axes mean nothing on warp:cpu (the harness runs the first value)."""

from __future__ import annotations

import math

import numpy as np

from gpgpu.backends import kernelsrc, occupancy
from gpgpu.workloads.mlp import layer_params
from gpgpu.workloads.mlp.chain import SOFTMAX_LOCAL, launch_shape, own_traffic, plans
from gpgpu.workloads.spec import Cell, Launch

GEMM_KERNELS, SOFTMAX_KERNELS = "gemm/gemm_warp.py", "softmax/softmax_warp.py"
BLOCK_DIM = 256


def array_of(device, host: np.ndarray):
    array = device.empty(host.shape, np.float32)
    device.fill(array, np.ascontiguousarray(host, np.float32))
    return array


def setup(cell: Cell, device, inputs: dict) -> Launch:
    gemm, softmax = kernelsrc.warp_module(GEMM_KERNELS), kernelsrc.warp_module(SOFTMAX_KERNELS)
    layers = plans(cell, inputs, None)
    batch, classes = cell.p["batch"], layers[-1].n
    block_dim = device.effective_block_dim(BLOCK_DIM)
    x = array_of(device, inputs["x"])
    commands, source = [], x
    for pl, (w, b) in zip(layers, layer_params(inputs)):
        out = device.empty((batch, pl.n), np.float32)
        args = [source, array_of(device, w), array_of(device, b.reshape(1, -1)), out, pl.m, pl.n, pl.k]
        if cell.variant == "naive":
            kernel, dim = gemm.naive_kernel(pl.activation, True), [pl.m, pl.n]
        else:
            kernel = gemm.blocked_kernel(pl.activation, True, pl.r, pl.c)
            dim = [math.ceil(pl.m / pl.r), math.ceil(pl.n / pl.c)]
        commands.append(device.launch(kernel, dim, args, block_dim=block_dim))
        source = out
    probs = device.empty((batch, classes), np.float32)
    probs.fill_(float("nan"))  # poisoned: a row nobody writes fails the check
    rows = math.ceil(batch / SOFTMAX_LOCAL) * SOFTMAX_LOCAL
    commands.append(device.launch(softmax.item_kernel(False), rows, [source, probs, batch, classes],
                                  block_dim=device.effective_block_dim(SOFTMAX_LOCAL)))
    device.synchronize()

    def run() -> None:
        for command in commands:
            command.launch()

    def read() -> np.ndarray:
        return device.download(probs, (batch, classes), np.float32)

    def end_to_end() -> None:
        device.fill(x, inputs["x"])
        run()
        read()

    return Launch(
        run=run,
        outputs=lambda: {"p": read()},
        end_to_end=end_to_end,
        own_traffic=own_traffic(layers),
        occupancy=occupancy.describe(device.info, block_dim, None, 0, block_dim=block_dim,
                                     shared_bytes_source="estimate"),
        launch_shape={**launch_shape(layers), "block_dim": block_dim, "api": "wp.launch (SIMT) per layer"},
    )


IMPLEMENTATIONS = {"naive": setup, "blocked": setup}
UNSUPPORTED: dict[str, str] = {}
