"""blur in OpenCL C (kernels/blur/blur.cl)."""

from __future__ import annotations

import numpy as np

from gpgpu.backends import occupancy
from gpgpu.errors import Skip
from gpgpu.workloads.blur import CHANNELS, PIXELS, WORKLOAD, merged_taps, own_traffic
from gpgpu.workloads.blur.geometry import (
    defines,
    grid,
    items_per_thread,
    require_local_memory,
    require_pixel,
)
from gpgpu.workloads.common import group_shape
from gpgpu.workloads.spec import Cell, Launch

KERNEL_FILE = "blur/blur.cl"
PASSES = {"direct-2d": ("blur_direct",), "separable-global": ("blur_rows", "blur_columns"),
          "separable-local": ("blur_rows_local", "blur_columns_local"),
          "fused-local": ("blur_fused_local",),
          "sliding-private": ("blur_sliding_private",),
          "image": ("blur_rows_image", "blur_columns_image"),
          "linear-sampling": ("blur_rows_linear", "blur_columns_linear")}
VECTOR_VARIANTS = ("direct-2d", "separable-global", "sliding-private")  # several pixels per work-item, as one vector
VECTOR_LANES = (1, 2, 4, 8, 16)  # OpenCL C vector widths


def setup(cell: Cell, device, inputs: dict) -> Launch:
    info, side = device.info, cell.p["size"]
    pixel = require_pixel(cell, PIXELS, "OpenCL C")
    items = _items(cell)
    gx, gy = group_shape(cell.p["group"], info.max_work_group_size, info.max_work_item_sizes)
    uses_local = WORKLOAD.trait(cell, "local")
    shared = require_local_memory(cell, gx, gy, info.local_mem_bytes) if uses_local else 0
    if WORKLOAD.trait(cell, "image") and not info.features.get("images"):
        raise Skip(f"{info.name} has no image support")
    taps = _taps(cell, inputs)
    built = device.build(KERNEL_FILE, _defines(cell, inputs, taps, gx, gy, items))
    kernels = [built.kernel(name) for name in PASSES[cell.variant]]
    reports = [device.kernel_report(built, name) for name in PASSES[cell.variant]]
    for report in reports:
        if report["max_work_group_size"] < gx * gy:
            raise Skip(f"group={cell.p['group']} exceeds this kernel's limit ({report['max_work_group_size']})")

    if WORKLOAD.trait(cell, "image"):
        src = ImageInput(device, inputs["image"], cell.p["host_memory"])
    else:
        src = device.input_buffer(inputs["image"], cell.p["host_memory"])
    weights = device.input_buffer(taps, "copy")
    image = inputs["image"]
    out = device.empty(image.shape, image.dtype)
    device.fill(out, np.nan, image.nbytes // 4)  # poisoned: NaN floats, a fixed byte pattern for uint8
    middle = _intermediate(device, cell, side)
    bx, by = grid(cell, gx, gy, items)
    global_size, local_size, q = (bx * gx, by * gy), (gx, gy), device.queue
    dims = (np.int32(side), np.int32(side))

    def run():
        if len(kernels) == 1:
            return kernels[0](q, global_size, local_size, src.arg, out, weights.arg, *dims)
        first = kernels[0](q, global_size, local_size, src.arg, middle, weights.arg, *dims)
        return [first, kernels[1](q, global_size, local_size, middle, out, weights.arg, *dims)]

    def end_to_end():
        src.upload()
        run()
        device.download(out, image.shape, image.dtype)

    return Launch(
        run=run,
        outputs=lambda: {"image": device.download(out, image.shape, image.dtype)},
        end_to_end=end_to_end,
        own_traffic=own_traffic(cell),
        occupancy=occupancy.describe(info, gx * gy, reports[0].get("registers"), shared,
                                     kernel=reports[0]["kernel"]),
        launch_shape={"global_size": list(global_size), "local_size": list(local_size),
                      "items_per_thread": items, "pixel": pixel,
                      **({"strip_rows": cell.p["strip_rows"]} if cell.variant == "sliding-private" else {}),
                      **({"fetches_per_pass": len(taps)} if WORKLOAD.trait(cell, "linear") else {})},
    )


def _taps(cell: Cell, inputs: dict) -> np.ndarray:
    """The weights the kernel reads: plain taps, or merged (offset, weight) pairs."""
    if not WORKLOAD.trait(cell, "linear"):
        return inputs["weights"]
    if cell.p["data"] == "integer":
        raise Skip("linear-sampling rounds tap positions in the filter: the exact integer case does not apply")
    return merged_taps(inputs["weights64"]).astype(np.float32)


def _items(cell: Cell) -> int:
    """Pixels per work-item: the vector variants take a whole OpenCL vector of them."""
    items = items_per_thread(cell, VECTOR_VARIANTS, "OpenCL C")
    lanes = items * CHANNELS[cell.p["pixel"]]
    if lanes not in VECTOR_LANES:
        raise Skip(f"items_per_thread={items} with pixel={cell.p['pixel']} makes {lanes} float lanes; "
                   f"OpenCL C vectors have {', '.join(map(str, VECTOR_LANES))}")
    return items


def _defines(cell: Cell, inputs: dict, taps: np.ndarray, gx: int, gy: int, items: int) -> dict:
    out = defines(cell, inputs["weights"], gx, gy)
    pixel = cell.p["pixel"]
    out.update(CHANNELS=CHANNELS[pixel], STORAGE_U8=int(pixel == "rgba8"), ITEMS=items,
               LANES=CHANNELS[pixel] * items)
    if cell.variant == "sliding-private":
        out["STRIP_ROWS"] = cell.p["strip_rows"]
        out["ROW_PER_TAP"] = int(cell.p["row_loads"] == "per-tap")
    if WORKLOAD.trait(cell, "linear"):
        out["MERGED"] = len(taps)
        if cell.p["weights"] == "compile-time":
            out["MERGED_LIST"] = ",".join(f"(float2)({float(o)!r}f,{float(w)!r}f)" for o, w in taps)  # no spaces: one -D option
    return out


def _intermediate(device, cell: Cell, side: int):
    """The row pass's float output: a buffer, or a float image the column pass samples."""
    channels = CHANNELS[cell.p["pixel"]]
    if WORKLOAD.trait(cell, "image"):
        cl = device.cl
        order = cl.channel_order.R if channels == 1 else cl.channel_order.RGBA
        fmt = cl.ImageFormat(order, cl.channel_type.FLOAT)
        return cl.create_image(device.ctx, cl.mem_flags.READ_WRITE, fmt, shape=(side, side))
    single_pass = WORKLOAD.trait(cell, "single-pass")
    return None if single_pass else device.empty((side, side, channels), np.float32)


def image_format(cl, pixel: str):
    """The image2d_t format of a stored image: uint8 as UNORM_INT8 (read_imagef gives value / 255,
    which the linear filter needs; the kernels scale back by 255 at the store)."""
    if pixel == "r32f":
        return cl.ImageFormat(cl.channel_order.R, cl.channel_type.FLOAT)
    kind = cl.channel_type.UNORM_INT8 if pixel == "rgba8" else cl.channel_type.FLOAT
    return cl.ImageFormat(cl.channel_order.RGBA, kind)


class ImageInput:
    """The source image as an image2d_t, uploaded by enqueue_copy (the only host strategy an
    image has here: host pointers and SVM do not back images)."""

    def __init__(self, device, host: np.ndarray, strategy: str):
        if strategy != "copy":
            raise Skip(f"host_memory={strategy}: the image variant uploads into an image2d_t (copy only)")
        cl = device.cl
        self.device, self.host = device, np.ascontiguousarray(host)
        pixel = "r32f" if host.ndim == 2 else ("rgba8" if host.dtype == np.uint8 else "rgba32f")
        self.region = (host.shape[1], host.shape[0])
        self.arg = cl.create_image(device.ctx, cl.mem_flags.READ_ONLY, image_format(cl, pixel), shape=self.region)
        self.upload()
        device.synchronize()

    def upload(self) -> None:
        cl = self.device.cl
        cl.enqueue_copy(self.device.queue, self.arg, self.host, origin=(0, 0),
                        region=self.region, is_blocking=False)


IMPLEMENTATIONS = {name: setup for name in PASSES}
