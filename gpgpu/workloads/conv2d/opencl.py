"""conv2d in OpenCL C (kernels/conv2d/conv2d.cl): one kernel per variant."""

from __future__ import annotations

import numpy as np

from gpgpu.backends import occupancy
from gpgpu.errors import Skip
from gpgpu.workloads.common import group_shape
from gpgpu.workloads.conv2d import own_traffic
from gpgpu.workloads.conv2d.geometry import defines, grid, require_local_memory
from gpgpu.workloads.spec import Cell, Launch

KERNEL_FILE = "conv2d/conv2d.cl"
KERNELS = {"direct": "conv2d_direct", "local-tile": "conv2d_local", "image": "conv2d_image"}


def setup(cell: Cell, device, inputs: dict) -> Launch:
    """Build, allocate, upload and poison; return the launch (nothing here is timed)."""
    info, side = device.info, cell.p["size"]
    gx, gy = group_shape(cell.p["group"], info.max_work_group_size, info.max_work_item_sizes)
    shared = require_local_memory(cell, gx, gy, info.local_mem_bytes) if cell.variant == "local-tile" else 0
    if cell.variant == "image" and not info.features.get("images"):
        raise Skip(f"{info.name} has no image support")
    name = KERNELS[cell.variant]
    built = device.build(KERNEL_FILE, defines(cell, inputs["mask"], gx, gy))
    kernel = built.kernel(name)
    report = device.kernel_report(built, name)
    if report["max_work_group_size"] < gx * gy:
        raise Skip(f"group={cell.p['group']} exceeds this kernel's limit ({report['max_work_group_size']})")

    if cell.variant == "image":
        src = ImageInput(device, inputs["image"], cell.p["host_memory"])
    else:
        src = device.input_buffer(inputs["image"], cell.p["host_memory"])
    # __constant and __global take the same buffer; compile-time leaves it unread
    mask = device.input_buffer(inputs["mask"].reshape(-1), "copy")
    out = device.empty((side, side), np.float32)
    device.fill(out, np.nan, side * side)  # poisoned: a kernel that writes nothing fails
    bx, by = grid(cell, gx, gy)
    global_size, local_size = (bx * gx, by * gy), (gx, gy)
    dims = (np.int32(side), np.int32(side))

    def run():
        return kernel(device.queue, global_size, local_size, src.arg, out, mask.arg, *dims)

    def end_to_end():
        src.upload()
        run()
        device.download(out, (side, side), np.float32)

    return Launch(
        run=run,
        outputs=lambda: {"image": device.download(out, (side, side), np.float32)},
        end_to_end=end_to_end,
        own_traffic=own_traffic(cell, gx, gy),
        occupancy=occupancy.describe(info, gx * gy, report.get("registers"), shared, kernel=name),
        launch_shape={"global_size": list(global_size), "local_size": list(local_size)},
    )


class ImageInput:
    """The source image as a CL_R / CL_FLOAT image2d_t, uploaded by enqueue_copy (the only host
    strategy an image has here: host pointers and SVM do not back images)."""

    def __init__(self, device, host: np.ndarray, strategy: str):
        if strategy != "copy":
            raise Skip(f"host_memory={strategy}: the image variant uploads into an image2d_t (copy only)")
        cl = device.cl
        self.device, self.host = device, np.ascontiguousarray(host, dtype=np.float32)
        fmt = cl.ImageFormat(cl.channel_order.R, cl.channel_type.FLOAT)
        self.arg = cl.create_image(device.ctx, cl.mem_flags.READ_ONLY, fmt, shape=self.host.shape[::-1])
        self.upload()
        device.synchronize()

    def upload(self) -> None:
        cl = self.device.cl
        cl.enqueue_copy(self.device.queue, self.arg, self.host, origin=(0, 0),
                        region=self.host.shape[::-1], is_blocking=False)


IMPLEMENTATIONS = {variant: setup for variant in KERNELS}
UNSUPPORTED: dict[str, str] = {}
