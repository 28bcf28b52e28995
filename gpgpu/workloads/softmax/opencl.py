"""softmax in OpenCL C (kernels/softmax/softmax.cl): one kernel, its passes loops over the row."""

from __future__ import annotations

import numpy as np

from gpgpu.backends import occupancy
from gpgpu.workloads.common import require_local_size
from gpgpu.workloads.softmax.geometry import OPENCL_EXP_ULPS, defines, local_bytes, plan
from gpgpu.workloads.spec import Cell, Launch

KERNEL_FILE = "softmax/softmax.cl"


def setup(cell: Cell, device, inputs: dict) -> Launch:
    info, x_host = device.info, inputs["x"]
    pl = plan(cell)
    require_local_size(pl.local_size, info.max_work_group_size, "the device's max work-group size")
    built = device.build(KERNEL_FILE, defines(pl))
    kernel = built.kernel("softmax")
    report = device.kernel_report(built, "softmax")
    require_local_size(pl.local_size, report["max_work_group_size"], "this kernel's work-group limit")

    x = device.input_buffer(x_host, cell.p["host_memory"])
    y = device.empty(x_host.shape, np.float32)
    device.fill(y, np.nan, x_host.size)  # poisoned: an element nobody writes fails the check
    args = (x.arg, y, np.uint32(pl.rows), np.uint32(pl.cols))
    q = device.queue

    def run():
        return kernel(q, (pl.global_size,), (pl.local_size,), *args)

    def end_to_end():
        x.upload()
        run()
        device.download(y, x_host.shape, np.float32)

    reported = {k: v for k, v in report.items() if k not in ("registers", "local_mem_bytes")}
    return Launch(
        run=run,
        outputs=lambda: {"y": device.download(y, x_host.shape, np.float32)},
        end_to_end=end_to_end,
        own_traffic=pl.own_traffic,
        occupancy=occupancy.describe(info, pl.local_size, report.get("registers"),
                                     report.get("local_mem_bytes", local_bytes(pl)), **reported),
        launch_shape={**pl.launch_shape(), "global_size": pl.global_size},
        check_context=pl.check_context(OPENCL_EXP_ULPS),
    )


IMPLEMENTATIONS = {"three-pass": setup, "online": setup}
UNSUPPORTED: dict[str, str] = {}
