"""sort peer baseline on CUDA: CuPy. The cell ids (float32, as the kernels), cupy.argsort (always
stable: Thrust's stable sort, a radix sort for integer keys) for order, bincount + cumsum for
cell_start."""

from __future__ import annotations

import numpy as np

from gpgpu.workloads.sort import ORIGIN, inv_cell
from gpgpu.workloads.spec import Cell, Launch


def setup(cell: Cell, device, inputs: dict) -> Launch:
    cp, grid = device.cupy, cell.p["grid"]
    origin, scale = np.float32(ORIGIN), inv_cell(grid)
    with cp.cuda.Device(device.index):
        positions = cp.asarray(inputs["positions"])
        cell_start = cp.zeros(grid ** 3 + 1, cp.uint32)
    box: dict = {}

    def build(pos):
        coords = cp.clip(cp.floor((pos[:, :3] - origin) * scale), 0, grid - 1).astype(cp.int32)
        cells = (coords[:, 2] * grid + coords[:, 1]) * grid + coords[:, 0]
        order = cp.argsort(cells)  # CuPy's argsort is always stable (kind=None means 'stable')
        cp.cumsum(cp.bincount(cells, minlength=grid ** 3), dtype=cp.uint32, out=cell_start[1:])
        return order

    def run():
        with cp.cuda.Device(device.index):
            box["order"] = build(positions)

    def end_to_end():
        with cp.cuda.Device(device.index):
            order = build(cp.asarray(inputs["positions"]))
            cp.asnumpy(order), cp.asnumpy(cell_start)

    def outputs() -> dict:
        with cp.cuda.Device(device.index):
            return {"order": cp.asnumpy(box["order"]).astype(np.uint32), "cell_start": cp.asnumpy(cell_start)}

    return Launch(run=run, outputs=outputs, end_to_end=end_to_end,
                  launch_shape={"call": "cupy.argsort(cells) (stable, Thrust); cumsum(bincount(cells))",
                                "n": cell.p["n"], "cells": grid ** 3})


IMPLEMENTATIONS = {"library": setup}
