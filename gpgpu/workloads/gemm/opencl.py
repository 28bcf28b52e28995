"""gemm in OpenCL C (kernels/gemm/gemm.cl), on the launch geometry every language shares.

One program per plan: gemm_naive, gemm_dot or gemm_tiled, and gemm_epilogue (the separate pass) beside it.
A separate epilogue is a second kernel on the same in-order queue; the timer spans both events."""

from __future__ import annotations

import numpy as np

from gpgpu.backends import occupancy
from gpgpu.errors import Skip
from gpgpu.workloads.gemm.geometry import own_traffic, plan
from gpgpu.workloads.spec import Cell, Launch

KERNEL_FILE = "gemm/gemm.cl"
EPILOGUE_GROUP = 64  # work-items along n of the separate pass


class Layer:
    """The built kernels and the buffers of one cell; run() enqueues the layer, returns its events."""

    def __init__(self, cell: Cell, device, inputs: dict):
        info = device.info
        self.device, self.pl = device, plan(cell).opencl(gpu=device.info.kind == "gpu")
        pl = self.pl
        pl.check_launch(info.max_work_group_size, info.max_work_item_sizes, info.local_mem_bytes,
                     "the device's max work-group size")
        built = device.build(KERNEL_FILE, pl.defines())
        self.name = "gemm_" + pl.kernel
        self.kernel = built.kernel(self.name)
        self.epilogue = built.kernel("gemm_epilogue")
        self.report = device.kernel_report(built, self.name)
        if self.report["max_work_group_size"] < pl.local_size:
            raise Skip(f"a {pl.gx}x{pl.gy} work-group exceeds this kernel's limit "
                       f"({self.report['max_work_group_size']})")
        self.x, self.w, self.b = (self.upload(inputs[name]) for name in ("x", "w", "b"))  # as stored
        self.out = device.empty((pl.m, pl.n), np.float32)
        device.fill(self.out, np.nan, pl.m * pl.n)  # poisoned: an output nobody writes fails the check
        device.synchronize()

    def upload(self, host: np.ndarray):
        """A device copy of an input in its own dtype (float32, or float16 for half storage)."""
        buffer = self.device.empty(host.shape, host.dtype)
        self.device.cl.enqueue_copy(self.device.queue, buffer, np.ascontiguousarray(host), is_blocking=True)
        return buffer

    def run(self):
        pl, q = self.pl, self.device.queue
        sizes = (np.uint32(pl.m), np.uint32(pl.n), np.uint32(pl.k))
        events = [self.kernel(q, pl.global_size, (pl.gx, pl.gy), self.x, self.w, self.b, self.out, *sizes)]
        if not pl.fused:
            width = -(-pl.n // EPILOGUE_GROUP) * EPILOGUE_GROUP
            events.append(self.epilogue(q, (width, pl.m), (EPILOGUE_GROUP, 1), self.b, self.out,
                                        np.uint32(pl.m), np.uint32(pl.n)))
        return events

    def read(self) -> np.ndarray:
        return self.device.download(self.out, (self.pl.m, self.pl.n), np.float32)


def setup(cell: Cell, device, inputs: dict) -> Launch:
    layer = Layer(cell, device, inputs)
    pl = layer.pl

    def end_to_end() -> None:
        cl, q = device.cl, device.queue
        for buffer, name in ((layer.x, "x"), (layer.w, "w"), (layer.b, "b")):
            cl.enqueue_copy(q, buffer, inputs[name], is_blocking=False)
        layer.run()
        layer.read()

    reported = {k: v for k, v in layer.report.items() if k not in ("registers", "local_mem_bytes")}
    return Launch(
        run=layer.run,
        outputs=lambda: {"out": layer.read()},
        end_to_end=end_to_end,
        own_traffic=own_traffic(pl),
        occupancy=occupancy.describe(device.info, pl.local_size, layer.report.get("registers"), pl.local_bytes,
                                     **reported),
        launch_shape={**pl.launch_shape(), "kernel": layer.name},
    )


IMPLEMENTATIONS = {v: setup for v in ("naive", "tiled-local", "blocked-1d", "blocked-2d", "vec4", "prefetch",
                                      "dot-blocked")}
