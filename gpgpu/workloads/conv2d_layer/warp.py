"""conv2d-layer in NVIDIA Warp (kernels/conv2d_layer/conv2d_layer_warp.py; im2col's GEMM is gemm's
SIMT register-blocked kernel from kernels/gemm/gemm_warp.py, shared as device code).

Warp runs a CPU kernel on one thread, so the launch axes mean nothing on warp:cpu (the harness runs
the first value). Warp and its kernels are imported inside setup."""

from __future__ import annotations

import math

import numpy as np

from gpgpu.backends import kernelsrc, occupancy
from gpgpu.workloads.conv2d_layer.geometry import direct_plan, gemm_plan, gemm_traffic, weights_matrix
from gpgpu.workloads.shared.gemm_tiles import parse_block
from gpgpu.workloads.spec import Cell, Launch

KERNELS = "conv2d_layer/conv2d_layer_warp.py"
GEMM_KERNELS = "gemm/gemm_warp.py"
BLOCK_DIM = 256


class Arrays:
    def __init__(self, device, inputs: dict, nhwc: bool, out_size: int):
        self.device = device
        self.weights = weights_matrix(inputs["w"], nhwc)
        self.x = self.upload(inputs["x"].reshape(-1))
        self.w = self.upload(self.weights)
        self.b = self.upload(inputs["b"])
        self.out = device.empty((out_size,), np.float32)
        self.out.fill_(float("nan"))  # poisoned: an output nobody writes fails the check
        self.size = out_size

    def upload(self, host: np.ndarray):
        array = self.device.empty(host.shape, np.float32)
        self.device.fill(array, np.ascontiguousarray(host, np.float32))
        return array

    def refresh(self, inputs: dict) -> None:
        self.device.fill(self.x, inputs["x"].reshape(-1))
        self.device.fill(self.w, self.weights)
        self.device.fill(self.b, inputs["b"])


def direct(cell: Cell, device, inputs: dict) -> dict:
    kernels = kernelsrc.warp_module(KERNELS)
    pl = direct_plan(cell, None, "")
    s = pl.shape
    arrays = Arrays(device, inputs, s.nhwc, s.pixels * s.k)
    kernel = kernels.direct_kernel(s.activation, s.nhwc, s.r, pl.per_item)
    dim = [s.n * pl.filter_blocks, s.h, s.w]
    block_dim = device.effective_block_dim(BLOCK_DIM)
    commands = [device.launch(kernel, dim, [arrays.x, arrays.w, arrays.b, arrays.out, s.c, s.k, s.h, s.w,
                                            pl.filter_blocks], block_dim=block_dim)]
    return {"commands": commands, "arrays": arrays, "block_dim": block_dim, "traffic": pl.own_traffic(),
            "shape": {"per_item": pl.per_item, "dim": dim, "api": "wp.launch (SIMT), per_item filters per thread"}}


def im2col(cell: Cell, device, inputs: dict) -> dict:
    """cols by the gather kernel, then gemm's register-blocked SIMT kernel (the `block` axis); nchw
    scatters the GEMM's (M, K) rows into channel planes with one more pass."""
    kernels, gemm = kernelsrc.warp_module(KERNELS), kernelsrc.warp_module(GEMM_KERNELS)
    s, pl = gemm_plan(cell, None)
    arrays = Arrays(device, inputs, s.nhwc, s.pixels * s.k)
    cols = device.empty((s.pixels, s.taps), np.float32)
    bias = arrays.b.reshape((1, s.k))
    rows = arrays.out.reshape((s.pixels, s.k)) if s.nhwc else device.empty((s.pixels, s.k), np.float32)
    block_dim = device.effective_block_dim(BLOCK_DIM)
    r, c = parse_block(cell.p["block"])
    commands = [
        device.launch(kernels.im2col_kernel(s.nhwc, s.r), [s.pixels, s.taps], [arrays.x, cols, s.c, s.h, s.w],
                      block_dim=block_dim),
        device.launch(gemm.blocked_kernel(s.activation, True, r, c), [math.ceil(s.pixels / r), math.ceil(s.k / c)],
                      [cols, arrays.w, bias, rows, s.pixels, s.k, s.taps], block_dim=block_dim),
    ]
    if not s.nhwc:
        commands.append(device.launch(kernels.nchw_store_kernel(), [s.pixels, s.k],
                                      [rows, arrays.out, s.k, s.h * s.w], block_dim=block_dim))
    return {"commands": commands, "arrays": arrays, "block_dim": block_dim, "traffic": gemm_traffic(s, pl, False),
            "shape": {"block": f"{r}x{c}", "api": "im2col kernel, gemm_warp.blocked_kernel (SIMT)"
                      + ("" if s.nhwc else ", a scatter into NCHW planes")}}


def implicit(cell: Cell, device, inputs: dict) -> dict:
    kernels = kernelsrc.warp_module(KERNELS)
    s, pl = gemm_plan(cell, None)
    arrays = Arrays(device, inputs, s.nhwc, s.pixels * s.k)
    r, c = parse_block(cell.p["block"])
    block_dim = device.effective_block_dim(BLOCK_DIM)
    kernel = kernels.implicit_kernel(s.activation, s.nhwc, s.r, r, c)
    dim = [math.ceil(s.pixels / r), math.ceil(s.k / c)]
    commands = [device.launch(kernel, dim, [arrays.x, arrays.w, arrays.b, arrays.out, s.pixels, s.k, s.c, s.h, s.w],
                              block_dim=block_dim)]
    return {"commands": commands, "arrays": arrays, "block_dim": block_dim, "traffic": gemm_traffic(s, pl, True),
            "shape": {"block": f"{r}x{c}", "dim": dim, "api": "wp.launch (SIMT), a register block gathering X"}}


BUILDERS = {"direct": direct, "im2col": im2col, "implicit-gemm": implicit}


def setup(cell: Cell, device, inputs: dict) -> Launch:
    layer = BUILDERS[cell.variant](cell, device, inputs)
    arrays, commands = layer["arrays"], layer["commands"]
    device.synchronize()

    def run() -> None:
        for command in commands:
            command.launch()

    def read() -> np.ndarray:
        return device.download(arrays.out, (arrays.size,), np.float32)

    def end_to_end() -> None:
        arrays.refresh(inputs)
        run()
        read()

    block_dim = layer["block_dim"]
    return Launch(
        run=run,
        outputs=lambda: {"out": read()},
        end_to_end=end_to_end,
        own_traffic=layer["traffic"],
        occupancy=occupancy.describe(device.info, block_dim, None, 0, block_dim=block_dim,
                                     shared_bytes_source="estimate"),
        launch_shape={**layer["shape"], "block_dim": block_dim},
    )


IMPLEMENTATIONS = {"direct": setup, "im2col": setup, "implicit-gemm": setup}
UNSUPPORTED: dict[str, str] = {}
