"""conv2d peer on CUDA: cupyx.scipy.ndimage.correlate(mode='nearest'), the float32 mask.
Runs only where cupy is installed (the GPU box); written against cupyx's SciPy-compatible API."""

from __future__ import annotations

from gpgpu.workloads.spec import Cell, Launch


def setup(cell: Cell, device, inputs: dict) -> Launch:
    cp = device.cupy
    from cupyx.scipy import ndimage

    with cp.cuda.Device(device.index):
        image, mask = cp.asarray(inputs["image"]), cp.asarray(inputs["mask"])
    box: dict = {}

    def run():
        with cp.cuda.Device(device.index):
            box["image"] = ndimage.correlate(image, mask, mode="nearest", output=cp.float32)

    return Launch(run=run, outputs=lambda: {"image": cp.asnumpy(box["image"])},
                  launch_shape={"call": "cupyx.scipy.ndimage.correlate(mode='nearest')"})


IMPLEMENTATIONS = {"library": setup}
