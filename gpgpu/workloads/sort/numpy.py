"""sort baseline: NumPy on the host. The cell ids (the same float32 formula as the kernels), then
np.argsort(kind="stable") for order and bincount + cumsum for cell_start: the reference itself,
timed."""

from __future__ import annotations

import numpy as np

from gpgpu.workloads.sort import cell_ids, cell_start_of
from gpgpu.workloads.spec import Cell, Launch


def setup(cell: Cell, device, inputs: dict) -> Launch:
    positions, grid = inputs["positions"], cell.p["grid"]
    box: dict = {}

    def run():
        cells = cell_ids(positions, grid)
        box["order"] = np.argsort(cells, kind="stable")
        box["cell_start"] = cell_start_of(cells, grid)

    return Launch(run=run, outputs=lambda: {"order": box["order"].astype(np.uint32),
                                            "cell_start": box["cell_start"].copy()},
                  launch_shape={"call": "np.argsort(cells, kind='stable'); cumsum(bincount(cells))",
                                "n": cell.p["n"], "cells": grid ** 3})


IMPLEMENTATIONS = {"library": setup}
