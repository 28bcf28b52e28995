"""blur peer on CUDA: cupyx.scipy.ndimage.gaussian_filter (sigma r/3, truncate 3 so the radius is
r, mode='nearest'); the integer case goes through correlate1d twice with the kernels' weights.
Runs only where cupy is installed (the GPU box); written against cupyx's SciPy-compatible API."""

from __future__ import annotations

from gpgpu.workloads.spec import Cell, Launch


def setup(cell: Cell, device, inputs: dict) -> Launch:
    cp = device.cupy
    from cupyx.scipy import ndimage

    r = cell.p["radius"]
    sigma = (r / 3.0, r / 3.0, 0.0)[:inputs["image"].ndim]  # RGBA: the image axes only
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
                blurred = ndimage.gaussian_filter(image, sigma, mode="nearest", truncate=3.0, output=cp.float32)
                box["image"] = (cp.clip(cp.rint(blurred), 0, 255).astype(cp.uint8)
                                if image.dtype == cp.uint8 else blurred)

    return Launch(run=run, outputs=lambda: {"image": cp.asnumpy(box["image"])},
                  launch_shape={"call": call})


IMPLEMENTATIONS = {"library": setup}
