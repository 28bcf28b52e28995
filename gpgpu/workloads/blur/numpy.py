"""blur baseline: two float32 NumPy passes over an edge-padded image (vectorised shifts)."""

from __future__ import annotations

import numpy as np

from gpgpu.workloads.spec import Cell, Launch


def separable_float32(image: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """float32 passes; an RGBA (h, w, 4) image is filtered on all channels at once, and uint8
    storage comes back rounded to nearest and saturated."""
    stored = image.dtype
    image = image.astype(np.float32, copy=False)
    r = len(weights) // 2
    h, w = image.shape[:2]
    channels = ((0, 0),) * (image.ndim - 2)
    padded = np.pad(image, ((0, 0), (r, r), *channels), mode="edge")
    rows = np.zeros_like(image)
    for k, wk in enumerate(weights):
        rows += wk * padded[:, k:k + w]
    padded = np.pad(rows, ((r, r), (0, 0), *channels), mode="edge")
    out = np.zeros_like(image)
    for k, wk in enumerate(weights):
        out += wk * padded[k:k + h, :]
    return to_storage(out, stored)


def to_storage(image: np.ndarray, dtype: np.dtype) -> np.ndarray:
    """Float results in the input's storage type: uint8 rounded to nearest and saturated."""
    if np.dtype(dtype) == np.uint8:
        return np.clip(np.rint(image), 0, 255).astype(np.uint8)
    return image.astype(dtype, copy=False)


def setup(cell: Cell, device, inputs: dict) -> Launch:
    image, weights = inputs["image"], inputs["weights"]
    box: dict = {}

    def run():
        box["image"] = separable_float32(image, weights)

    return Launch(run=run, outputs=lambda: {"image": box["image"]},
                  launch_shape={"call": "numpy separable float32"})


IMPLEMENTATIONS = {"library": setup}
