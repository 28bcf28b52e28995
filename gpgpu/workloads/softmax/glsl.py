"""softmax in GLSL compute (kernels/softmax/softmax.comp), on the launch geometry every language shares.

llvmpipe ends every shader loop after 65535 trips (nested loops counted together): a cell whose
invocation would loop longer (a work-item per row of more than ~21k columns, three passes) is a
skip with that reason rather than a truncated row."""

from __future__ import annotations

import numpy as np

from gpgpu.backends import occupancy
from gpgpu.workloads.common import require_local_size
from gpgpu.workloads.softmax.geometry import GLSL_EXP_ULPS, GLSL_EXP_ULPS_PER_ARG, defines, local_bytes, plan
from gpgpu.workloads.spec import Cell, Launch

KERNEL_FILE = "softmax/softmax.comp"


def setup(cell: Cell, device, inputs: dict) -> Launch:
    info, x_host = device.info, inputs["x"]
    pl = plan(cell)
    require_local_size(pl.local_size, info.max_work_group_size, "GL_MAX_COMPUTE_WORK_GROUP_INVOCATIONS")
    require_local_size(pl.local_size, info.max_work_item_sizes[0], "GL_MAX_COMPUTE_WORK_GROUP_SIZE.x")
    device.require_loop(pl.loop_trips, "a work-item's passes over its share of the row")
    grid = device.grid(pl.groups)  # a launch the device cannot take is a skip, here
    shared = local_bytes(pl, two_arrays=True)
    program = device.build(KERNEL_FILE, defines(pl), shared)

    x = device.input_buffer(x_host, cell.p["host_memory"])
    device.check_storage(x_host.nbytes, "the output")
    y = device.empty(x_host.shape, np.float32)
    device.fill(y, np.nan, x_host.size)  # poisoned: an element nobody writes fails the check

    def run() -> None:
        program.dispatch(pl.groups, {0: x.arg, 1: y}, rows=pl.rows, cols=pl.cols)

    def end_to_end() -> None:
        x.upload()
        run()
        device.download(y, x_host.shape, np.float32)

    report = device.kernel_report(program)
    return Launch(
        run=run,
        outputs=lambda: {"y": device.download(y, x_host.shape, np.float32)},
        end_to_end=end_to_end,
        own_traffic=pl.own_traffic,
        occupancy=occupancy.describe(info, pl.local_size, None, shared,
                                     **{k: v for k, v in report.items() if k != "shared_bytes"}),
        launch_shape={**pl.launch_shape(), "dispatch": list(grid)},
        check_context=pl.check_context(GLSL_EXP_ULPS, GLSL_EXP_ULPS_PER_ARG),
    )


IMPLEMENTATIONS = {"three-pass": setup, "online": setup}
UNSUPPORTED: dict[str, str] = {}
