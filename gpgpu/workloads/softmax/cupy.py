"""softmax peer baseline on CUDA: NumPy's float32 steps (numpy.py) run by CuPy's element-wise and
reduction kernels."""

from __future__ import annotations

from gpgpu.workloads.softmax.numpy import CALL, LibrarySoftmax
from gpgpu.workloads.spec import Cell, Launch


def setup(cell: Cell, device, inputs: dict) -> Launch:
    cp = device.cupy
    with cp.cuda.Device(device.index):
        softmax = LibrarySoftmax(cp, cp.asarray(inputs["x"]))

    def run():
        with cp.cuda.Device(device.index):
            softmax()

    def end_to_end():
        with cp.cuda.Device(device.index):
            softmax(cp.asarray(inputs["x"]))
            cp.asnumpy(softmax.out)

    return Launch(run=run, outputs=lambda: {"y": cp.asnumpy(softmax.out)}, end_to_end=end_to_end,
                  launch_shape={"call": f"cupy: {CALL}"}, check_context={"serial_chain": cell.p["cols"]})


IMPLEMENTATIONS = {"library": setup}
