"""conv2d-layer in OpenCL C (kernels/conv2d_layer/conv2d_layer.cl, which includes gemm/gemm.cl for
the GEMM variants). im2col is two kernels on one in-order queue (the gather, then gemm's vec4
kernel); the timer spans both events."""

from __future__ import annotations

import numpy as np

from gpgpu.backends import occupancy
from gpgpu.errors import Skip
from gpgpu.workloads.conv2d_layer.geometry import (IM2COL_GROUP, direct_plan, gemm_defines, gemm_plan, gemm_traffic,
                                                   im2col_defines, weights_matrix)
from gpgpu.workloads.spec import Cell, Launch

KERNEL_FILE = "conv2d_layer/conv2d_layer.cl"


class Buffers:
    """The layer's device buffers: input (in the cell's layout), weights as the GEMM's (K, C R R)
    matrix in the layout's tap order, bias, and the NaN-poisoned output."""

    def __init__(self, device, inputs: dict, nhwc: bool, out_size: int):
        self.device = device
        self.weights = weights_matrix(inputs["w"], nhwc)
        self.x, self.w, self.b = (self.upload(a) for a in (inputs["x"], self.weights, inputs["b"]))
        self.out = device.empty((out_size,), np.float32)
        device.fill(self.out, np.nan, out_size)  # poisoned: an output nobody writes fails the check

    def upload(self, host: np.ndarray):
        buffer = self.device.empty(host.shape, np.float32)
        self.device.cl.enqueue_copy(self.device.queue, buffer, np.ascontiguousarray(host, np.float32),
                                    is_blocking=True)
        return buffer

    def refresh(self, inputs: dict) -> None:
        """end-to-end: the input and the (already ordered) weights cross again."""
        cl, q = self.device.cl, self.device.queue
        for buffer, host in ((self.x, inputs["x"]), (self.w, self.weights), (self.b, inputs["b"])):
            cl.enqueue_copy(q, buffer, host, is_blocking=False)


def built_kernel(device, defines: dict, name: str, local_size: int):
    built = device.build(KERNEL_FILE, defines)
    report = device.kernel_report(built, name)
    if report["max_work_group_size"] < local_size:
        raise Skip(f"a work-group of {local_size} exceeds this kernel's limit ({report['max_work_group_size']})")
    return built.kernel(name), report


def direct(cell: Cell, device, inputs: dict) -> dict:
    info = device.info
    pl = direct_plan(cell, info.max_work_group_size, "the device's max work-group size")
    s = pl.shape
    kernel, report = built_kernel(device, pl.defines(), "conv_direct", pl.local_size)
    buf = Buffers(device, inputs, s.nhwc, s.pixels * s.k)
    gx, gy, gz = pl.groups
    size, local = (gx * pl.gx, gy * pl.gy, gz), (pl.gx, pl.gy, 1)

    def run():
        return kernel(device.queue, size, local, buf.x, buf.w, buf.b, buf.out)

    return {"run": run, "buffers": buf, "report": report, "local_size": pl.local_size, "local_bytes": 0,
            "traffic": pl.own_traffic(), "shape": {**pl.launch_shape(), "kernel": "conv_direct"}}


def gemm(cell: Cell, device, inputs: dict) -> dict:
    info, implicit = device.info, cell.variant == "implicit-gemm"
    s, pl = gemm_plan(cell, cell.p["vector"])
    pl.check_launch(info.max_work_group_size, info.max_work_item_sizes, info.local_mem_bytes,
                    "the device's max work-group size")
    kernel, report = built_kernel(device, gemm_defines(s, pl, implicit), "gemm_tiled", pl.local_size)
    buf = Buffers(device, inputs, s.nhwc, s.pixels * s.k)
    sizes = (np.uint32(pl.m), np.uint32(pl.n), np.uint32(pl.k))
    q = device.queue
    if implicit:
        def run():
            return [kernel(q, pl.global_size, (pl.gx, pl.gy), buf.x, buf.w, buf.b, buf.out, *sizes)]
    else:
        gather, _ = built_kernel(device, im2col_defines(s), "conv_im2col", IM2COL_GROUP)
        cols = device.empty((s.pixels, s.taps), np.float32)
        gather_size = (-(-s.taps // IM2COL_GROUP) * IM2COL_GROUP, s.pixels)

        def run():
            first = gather(q, gather_size, (IM2COL_GROUP, 1), buf.x, cols, np.uint32(s.pixels))
            return [first, kernel(q, pl.global_size, (pl.gx, pl.gy), cols, buf.w, buf.b, buf.out, *sizes)]

    shape = {**pl.shape(), "kernel": "gemm_tiled (vec4)" + (", X gathered" if implicit else " after conv_im2col"),
             "im2col_bytes": 0 if implicit else 4 * s.pixels * s.taps}
    return {"run": run, "buffers": buf, "report": report, "local_size": pl.local_size, "local_bytes": pl.local_bytes,
            "traffic": gemm_traffic(s, pl, implicit), "shape": shape}


def setup(cell: Cell, device, inputs: dict) -> Launch:
    layer = (direct if cell.variant == "direct" else gemm)(cell, device, inputs)
    buf, run = layer["buffers"], layer["run"]
    device.synchronize()
    size = buf.out.size // 4

    def read() -> np.ndarray:
        return device.download(buf.out, (size,), np.float32)

    def end_to_end() -> None:
        buf.refresh(inputs)
        run()
        read()

    report = layer["report"]
    reported = {k: v for k, v in report.items() if k not in ("registers", "local_mem_bytes")}
    return Launch(
        run=run,
        outputs=lambda: {"out": read()},
        end_to_end=end_to_end,
        own_traffic=layer["traffic"],
        occupancy=occupancy.describe(device.info, layer["local_size"], report.get("registers"),
                                     layer["local_bytes"], **reported),
        launch_shape=layer["shape"],
    )


IMPLEMENTATIONS = {"direct": setup, "im2col": setup, "implicit-gemm": setup}
UNSUPPORTED: dict[str, str] = {}
