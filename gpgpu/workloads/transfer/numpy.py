"""transfer baseline on the host: np.copyto between aligned arrays, the memcpy a CPU device's
"transfer" cannot beat (its memory is the host's)."""

from __future__ import annotations

import numpy as np

from gpgpu.errors import Skip
from gpgpu.workloads.spec import Cell, Launch
from gpgpu.workloads.transfer.launch import Move, poisoned, transfer_launch


def library(cell: Cell, device, inputs: dict) -> Launch:
    if cell.p["strategy"] != "pageable":
        raise Skip(f"strategy={cell.p['strategy']}: numpy has one kind of host memory (pageable)")
    if cell.p["direction"] == "download":
        raise Skip("a host memcpy has no direction: direction=upload is the same np.copyto")
    x = inputs["x"]
    target = poisoned(x.size)
    move = Move(lambda: np.copyto(target, x), lambda: target.copy(), "np.copyto between aligned host arrays")
    return transfer_launch(cell, device, move, api="numpy", strategy="pageable", direction=cell.p["direction"])


IMPLEMENTATIONS = {"library": library}
UNSUPPORTED = {"bandwidth": "numpy has no device: its copy is transfer/library",
               "unified": "numpy has no device memory", "overlap": "numpy has no device to overlap with"}
