"""blur peer on CUDA: cupyx.scipy.ndimage.gaussian_filter (sigma r/3, truncate 3 so the radius is
r, mode='nearest'); the integer case goes through correlate1d twice with the kernels' weights.
Runs only where cupy is installed (the GPU box); written against cupyx's SciPy-compatible API."""

from __future__ import annotations

from gpgpu.workloads.blur import serial_chain
from gpgpu.workloads.reduce.host import require_host_memory
from gpgpu.workloads.spec import Cell, Launch


def setup(cell: Cell, device, inputs: dict) -> Launch:
    require_host_memory(cell, device)
    cp = device.cupy
    from cupyx.scipy import ndimage

    r = cell.p["radius"]
    with cp.cuda.Device(device.index):
        image = cp.asarray(inputs["image"])
        weights = cp.asarray(inputs["weights"])
    box: dict = {}
    if cell.p["data"] == "integer":
        call = "cupyx.scipy.ndimage.correlate1d x2"

        def run():
            with cp.cuda.Device(device.index):
                rows = ndimage.correlate1d(image, weights, axis=1, mode="nearest")
                box["image"] = ndimage.correlate1d(rows, weights, axis=0, mode="nearest")
    else:
        call = "cupyx.scipy.ndimage.gaussian_filter"

        def run():
            with cp.cuda.Device(device.index):
                box["image"] = ndimage.gaussian_filter(image, r / 3.0, mode="nearest", truncate=3.0)

    return Launch(run=run, outputs=lambda: {"image": cp.asnumpy(box["image"])},
                  launch_shape={"call": call, "serial_chain": serial_chain(cell)})


IMPLEMENTATIONS = {"library": setup}
