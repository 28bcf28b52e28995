"""conv2d baseline: float32 NumPy, one shifted multiply-add per tap over the edge-padded image
(the reference's path, in float32)."""

from __future__ import annotations

import numpy as np

from gpgpu.workloads.spec import Cell, Launch


def correlate_float32(image: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """out = sum over taps of mask[j, i] * padded[j:j + h, i:i + w], every product and sum float32."""
    k = mask.shape[0]
    r = k // 2
    h, w = image.shape
    padded = np.pad(image.astype(np.float32, copy=False), r, mode="edge")
    out = np.zeros((h, w), np.float32)
    product = np.empty((h, w), np.float32)  # one scratch array, not a temporary per tap
    for j in range(k):
        for i in range(k):
            np.multiply(padded[j:j + h, i:i + w], mask[j, i], out=product)
            out += product
    return out


def setup(cell: Cell, device, inputs: dict) -> Launch:
    image, mask = inputs["image"], inputs["mask"].astype(np.float32)
    box: dict = {}

    def run():
        box["image"] = correlate_float32(image, mask)

    return Launch(run=run, outputs=lambda: {"image": box["image"]},
                  launch_shape={"call": "numpy float32 shifted sums over np.pad(mode='edge')"})


IMPLEMENTATIONS = {"library": setup}
