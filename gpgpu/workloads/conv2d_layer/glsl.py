"""conv2d-layer in GLSL compute (kernels/conv2d_layer/conv2d_layer.comp, which includes
gemm/gemm_core.comp for the GEMM variants).

llvmpipe ends every shader loop after 65535 trips, nested loops counted together: the direct
kernel's tap loops are guarded (a layer too deep for one invocation is a skip with the reason), and
the GEMM's depth C R R is split into k-chunks over several dispatches carrying partial sums in out,
as gemm does. GLSL vectors stop at 4 lanes; the GEMM reads X and W as vec4 only when C R R % 4 == 0
and X is a matrix (im2col); the implicit GEMM gathers X element by element."""

from __future__ import annotations

import numpy as np

from gpgpu.backends import occupancy
from gpgpu.errors import Skip
from gpgpu.workloads.conv2d_layer.geometry import (IM2COL_GROUP, direct_plan, gemm_defines, gemm_plan, gemm_traffic,
                                                   im2col_defines, weights_matrix)
from gpgpu.workloads.spec import Cell, Launch

KERNEL_FILE = "conv2d_layer/conv2d_layer.comp"
ACCUMULATE, LAST = 1, 2  # gemm_core.comp's chunk_flags


class Buffers:
    """Input (in the cell's layout), weights as the GEMM's (K, C R R) matrix, bias, poisoned output."""

    def __init__(self, device, inputs: dict, nhwc: bool, out_size: int):
        self.device = device
        self.weights = weights_matrix(inputs["w"], nhwc)
        self.hosts = {"x": inputs["x"], "w": self.weights, "b": inputs["b"]}
        for name, host in self.hosts.items():
            device.check_storage(host.nbytes, f"{name}, a buffer")
        self.x, self.w, self.b = (device.empty(h.shape, np.float32) for h in self.hosts.values())
        self.upload()
        self.out = device.empty((out_size,), np.float32)
        self.size = out_size
        device.fill(self.out, np.nan, out_size)  # poisoned: an output nobody writes fails the check

    def upload(self, inputs: dict | None = None) -> None:
        self.device.barrier()
        hosts = self.hosts if inputs is None else {**self.hosts, "x": inputs["x"], "b": inputs["b"]}
        for buffer, name in ((self.x, "x"), (self.w, "w"), (self.b, "b")):
            buffer.write(np.ascontiguousarray(hosts[name], np.float32))


def direct(cell: Cell, device, inputs: dict) -> dict:
    info = device.info
    pl = direct_plan(cell, info.max_work_group_size, "GL_MAX_COMPUTE_WORK_GROUP_INVOCATIONS")
    device.require_loop(pl.loop_trips(), "one invocation's loops over C, R and R")
    gx, gy, gz = pl.groups
    count = gx * gy * gz
    device.grid(count)  # a launch the device cannot take is a skip, here
    program = device.build(KERNEL_FILE, pl.defines(), 0)
    s = pl.shape
    buf = Buffers(device, inputs, s.nhwc, s.pixels * s.k)

    def run() -> None:
        program.dispatch(count, {0: buf.x, 1: buf.w, 2: buf.b, 3: buf.out}, groups_x=gx, groups_y=gy)
        device.barrier()

    return {"run": run, "buffers": buf, "program": program, "local_size": pl.local_size, "local_bytes": 0,
            "traffic": pl.own_traffic(), "shape": {**pl.launch_shape(), "dispatch": list(device.grid(count))}}


def gemm(cell: Cell, device, inputs: dict) -> dict:
    info, implicit = device.info, cell.variant == "implicit-gemm"
    if cell.p["vector"] != 4:
        raise Skip(f"vector={cell.p['vector']}: GLSL vectors have at most 4 components")
    s, pl = gemm_plan(cell, 4)
    pl.check_launch(info.max_work_group_size, info.max_work_item_sizes, info.local_mem_bytes,
                    "GL_MAX_COMPUTE_WORK_GROUP_INVOCATIONS")
    chunks = pl.k_chunks(info.features.get("loop_limit"))
    device.require_loop(pl.loop_iterations(max(e - b for b, e in chunks)), "one dispatch's k loop")
    groups_n, groups_m = pl.groups
    count = groups_n * groups_m
    device.grid(count)
    vec_global = int(not implicit and pl.k % 4 == 0)
    flags = {**gemm_defines(s, pl, implicit, suffix=""), "VEC4_GLOBAL": vec_global, "KERNEL_EPILOGUE": 0}
    program = device.build(KERNEL_FILE, flags, pl.local_bytes)
    buf = Buffers(device, inputs, s.nhwc, s.pixels * s.k)
    sizes = dict(M=pl.m, N=pl.n, K=pl.k, groups_n=groups_n)
    last = len(chunks) - 1

    def multiply(x) -> None:
        bound = {0: x, 1: buf.w, 2: buf.b, 3: buf.out, 4: x, 5: buf.w}
        for index, (begin, end) in enumerate(chunks):
            flags = (ACCUMULATE if index else 0) | (LAST if index == last else 0)
            program.dispatch(count, bound, **sizes, k_begin=begin, k_end=end, chunk_flags=flags)
            device.barrier()  # the next chunk reads out

    if implicit:
        def run() -> None:
            multiply(buf.x)
    else:
        device.check_storage(4 * s.pixels * s.taps, "the im2col buffer")
        gather = device.build(KERNEL_FILE, im2col_defines(s), 0)
        cols = device.empty((s.pixels, s.taps), np.float32)
        gather_x = -(-s.taps // IM2COL_GROUP)
        device.grid(gather_x * s.pixels)

        def run() -> None:
            gather.dispatch(gather_x * s.pixels, {0: buf.x, 1: cols}, groups_x=gather_x, M=s.pixels)
            device.barrier()
            multiply(cols)

    shape = {**pl.shape(), "k_chunks": len(chunks), "vec4_global_loads": bool(vec_global),
             "kernel": "gemm_core (vec4)" + (", X gathered" if implicit else " after im2col")}
    return {"run": run, "buffers": buf, "program": program, "local_size": pl.local_size,
            "local_bytes": pl.local_bytes, "traffic": gemm_traffic(s, pl, implicit), "shape": shape}


def setup(cell: Cell, device, inputs: dict) -> Launch:
    layer = (direct if cell.variant == "direct" else gemm)(cell, device, inputs)
    buf, run = layer["buffers"], layer["run"]
    device.synchronize()

    def read() -> np.ndarray:
        return device.download(buf.out, (buf.size,), np.float32)

    def end_to_end() -> None:
        buf.upload(inputs)
        run()
        read()

    report = device.kernel_report(layer["program"])
    return Launch(
        run=run,
        outputs=lambda: {"out": read()},
        end_to_end=end_to_end,
        own_traffic=layer["traffic"],
        occupancy=occupancy.describe(device.info, layer["local_size"], None, layer["local_bytes"],
                                     **{k: v for k, v in report.items() if k != "shared_bytes"}),
        launch_shape=layer["shape"],
    )


IMPLEMENTATIONS = {"direct": setup, "im2col": setup, "implicit-gemm": setup}
UNSUPPORTED: dict[str, str] = {}
