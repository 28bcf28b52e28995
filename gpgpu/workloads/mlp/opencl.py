"""mlp in OpenCL C: gemm's kernels (kernels/gemm/gemm.cl) for the dense layers and softmax's
(kernels/softmax/softmax.cl) for the output, built from those files as they are (device code is
shared; no workload's Python is), enqueued in order on one queue: the timer spans every event."""

from __future__ import annotations

import numpy as np

from gpgpu.backends import occupancy
from gpgpu.errors import Skip
from gpgpu.workloads.mlp import layer_params
from gpgpu.workloads.mlp.chain import SOFTMAX_LOCAL, launch_shape, own_traffic, plans, softmax_defines
from gpgpu.workloads.spec import Cell, Launch

GEMM_FILE, SOFTMAX_FILE = "gemm/gemm.cl", "softmax/softmax.cl"


def kernel_of(device, path: str, defines: dict, name: str, local_size: int):
    built = device.build(path, defines)
    report = device.kernel_report(built, name)
    if report["max_work_group_size"] < local_size:
        raise Skip(f"a work-group of {local_size} exceeds {name}'s limit ({report['max_work_group_size']})")
    return built.kernel(name), report


def upload(device, host: np.ndarray):
    buffer = device.empty(host.shape, np.float32)
    device.cl.enqueue_copy(device.queue, buffer, np.ascontiguousarray(host, np.float32), is_blocking=True)
    return buffer


def setup(cell: Cell, device, inputs: dict) -> Launch:
    info, q = device.info, device.queue
    layers = plans(cell, inputs, cell.p["vector"] if cell.variant == "blocked" else None)
    batch = cell.p["batch"]
    x = upload(device, inputs["x"])
    steps, reports, source = [], [], x
    for pl, (w, b) in zip(layers, layer_params(inputs)):
        pl.check_launch(info.max_work_group_size, info.max_work_item_sizes, info.local_mem_bytes,
                        "the device's max work-group size")
        name = "gemm_naive" if pl.tk == 0 else "gemm_tiled"
        kernel, report = kernel_of(device, GEMM_FILE, pl.defines(), name, pl.local_size)
        out = device.empty((batch, pl.n), np.float32)
        args = (source, upload(device, w), upload(device, b), out, np.uint32(pl.m), np.uint32(pl.n), np.uint32(pl.k))
        steps.append((kernel, pl.global_size, (pl.gx, pl.gy), args))
        reports.append(report)
        source = out
    softmax, _ = kernel_of(device, SOFTMAX_FILE, softmax_defines(), "softmax", SOFTMAX_LOCAL)
    probs = device.empty((batch, layers[-1].n), np.float32)
    device.fill(probs, np.nan, batch * layers[-1].n)  # poisoned: a row nobody writes fails the check
    rows = -(-batch // SOFTMAX_LOCAL) * SOFTMAX_LOCAL
    steps.append((softmax, (rows,), (SOFTMAX_LOCAL,), (source, probs, np.uint32(batch), np.uint32(layers[-1].n))))
    device.synchronize()

    def run():
        return [kernel(q, size, local, *args) for kernel, size, local, args in steps]

    def read() -> np.ndarray:
        return device.download(probs, (batch, layers[-1].n), np.float32)

    def end_to_end() -> None:
        device.cl.enqueue_copy(q, x, inputs["x"], is_blocking=False)
        run()
        read()

    first = reports[0]
    return Launch(
        run=run,
        outputs=lambda: {"p": read()},
        end_to_end=end_to_end,
        own_traffic=own_traffic(layers),
        occupancy=occupancy.describe(info, layers[0].local_size, first.get("registers"), layers[0].local_bytes,
                                     **{k: v for k, v in first.items() if k not in ("registers", "local_mem_bytes")}),
        launch_shape=launch_shape(layers),
    )


IMPLEMENTATIONS = {"naive": setup, "blocked": setup}
UNSUPPORTED: dict[str, str] = {}
