"""conv2d peer: scipy.ndimage.correlate(mode='nearest') with the float32 mask, float32 output
(SciPy accumulates in float64 and rounds once)."""

from __future__ import annotations

import numpy as np

from gpgpu.workloads.spec import Cell, Launch


def setup(cell: Cell, device, inputs: dict) -> Launch:
    from scipy import ndimage

    image, mask = inputs["image"], inputs["mask"]
    box: dict = {}

    def run():
        box["image"] = ndimage.correlate(image, mask, mode="nearest", output=np.float32)

    return Launch(run=run, outputs=lambda: {"image": box["image"]},
                  launch_shape={"call": "scipy.ndimage.correlate(mode='nearest')"})


IMPLEMENTATIONS = {"library": setup}
