"""blur peer: OpenCV GaussianBlur (ksize 2r+1, sigma r/3, BORDER_REPLICATE); the integer case
goes through sepFilter2D with the same integer weights the kernels use.

rgba8: OpenCV's native 8-bit GaussianBlur filters with fixed-point weights and misses the 1 LSB
tolerance (by up to 1.6 LSB, measured at 256^2, r = 1 and 8), so the peer converts to float32, runs
the float32 path and rounds; the cell's `call` says so."""

from __future__ import annotations

import numpy as np

from gpgpu.workloads.blur.numpy import to_storage
from gpgpu.workloads.spec import Cell, Launch


def setup(cell: Cell, device, inputs: dict) -> Launch:
    cv2, r = device.cv2, cell.p["radius"]
    image, weights = inputs["image"], inputs["weights"]
    box: dict = {}
    if cell.p["data"] == "integer":
        call = "cv2.sepFilter2D"
        run = lambda: box.update(image=cv2.sepFilter2D(image, -1, weights, weights,
                                                        borderType=cv2.BORDER_REPLICATE))
    else:
        call = "cv2.GaussianBlur" + (" (float32, rounded to uint8)" if image.dtype == np.uint8 else "")
        size = 2 * r + 1

        def run():
            blurred = cv2.GaussianBlur(image.astype(np.float32, copy=False), (size, size), r / 3.0,
                                       sigmaY=r / 3.0, borderType=cv2.BORDER_REPLICATE)
            box["image"] = to_storage(blurred, image.dtype)
    return Launch(run=run, outputs=lambda: {"image": box["image"]},
                  launch_shape={"call": call})


IMPLEMENTATIONS = {"library": setup}
