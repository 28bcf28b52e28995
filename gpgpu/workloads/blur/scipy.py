"""blur peer: scipy.ndimage.gaussian_filter (sigma r/3, radius r, mode='nearest'); the integer
case goes through correlate1d twice with the kernels' integer weights."""

from __future__ import annotations

import numpy as np

from gpgpu.workloads.blur.numpy import to_storage
from gpgpu.workloads.spec import Cell, Launch


def setup(cell: Cell, device, inputs: dict) -> Launch:
    from scipy import ndimage

    r, image, weights = cell.p["radius"], inputs["image"], inputs["weights"]
    # RGBA: filter the two image axes only; uint8 computed in float32, then rounded (SciPy's own
    # integer output truncates)
    sigma, radius = (r / 3.0, r / 3.0, 0.0)[:image.ndim], (r, r, 0)[:image.ndim]
    box: dict = {}
    if cell.p["data"] == "integer":
        call = "scipy.ndimage.correlate1d x2"

        def run():
            rows = ndimage.correlate1d(image, weights, axis=1, mode="nearest")
            box["image"] = ndimage.correlate1d(rows, weights, axis=0, mode="nearest")
    else:
        call = "scipy.ndimage.gaussian_filter"

        def run():
            blurred = ndimage.gaussian_filter(image, sigma, mode="nearest", radius=radius, output=np.float32)
            box["image"] = to_storage(blurred, image.dtype)

    return Launch(run=run, outputs=lambda: {"image": box["image"]},
                  launch_shape={"call": call})


IMPLEMENTATIONS = {"library": setup}
