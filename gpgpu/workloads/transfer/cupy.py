"""transfer baseline on CUDA: CuPy's copies from pageable and pinned host memory (cudaMemcpy,
ndarray.set / ndarray.get), the bar the kernel backends' pinned copies are held to on a GPU."""

from __future__ import annotations

import numpy as np

from gpgpu.errors import Skip
from gpgpu.workloads.spec import Cell, Launch
from gpgpu.workloads.transfer import PATTERN_MULTIPLIER
from gpgpu.workloads.transfer.launch import Move, poisoned, transfer_launch


def library(cell: Cell, device, inputs: dict) -> Launch:
    strategy, direction = cell.p["strategy"], cell.p["direction"]
    if strategy not in ("pageable", "pinned"):
        raise Skip(f"strategy={strategy}: the CuPy baseline copies from pageable or pinned memory only")
    cp, x = device.cupy, inputs["x"]
    with cp.cuda.Device(device.index):
        target = cp.empty(x.size, dtype=cp.uint32)
        host = pinned_words(cp, x.size) if strategy == "pinned" else poisoned(x.size)
        if direction == "upload":
            np.copyto(host, x)
            target.fill(0xFFFFFFFF)
            move = Move(lambda: target.set(host), lambda: cp.asnumpy(target),
                        f"cupy.ndarray.set from {strategy} memory")
        else:
            host.fill(0xFFFFFFFF)
            seed = cp.uint32(int(inputs["seed"][0]))
            target[...] = (cp.arange(x.size, dtype=cp.uint32) * cp.uint32(PATTERN_MULTIPLIER)) ^ seed
            move = Move(lambda: target.get(out=host), lambda: host.copy(), f"cupy.ndarray.get into {strategy} memory")
        device.synchronize()
    move.keep = (target, host)
    return transfer_launch(cell, device, move, api="cupy", strategy=strategy, direction=direction)


def pinned_words(cp, count: int) -> np.ndarray:
    memory = cp.cuda.alloc_pinned_memory(4 * count)
    return np.frombuffer(memory, np.uint32, count)  # the array holds the pinned block alive


IMPLEMENTATIONS = {"library": library}
UNSUPPORTED = {"bandwidth": "cupy's copies are transfer/library", "unified": "the CuPy baseline measures copies only",
               "overlap": "the CuPy baseline measures copies only"}
