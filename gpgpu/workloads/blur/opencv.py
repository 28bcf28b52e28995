"""blur peer: OpenCV GaussianBlur (ksize 2r+1, sigma r/3, BORDER_REPLICATE); the integer case
goes through sepFilter2D with the same integer weights the kernels use."""

from __future__ import annotations

from gpgpu.workloads.blur import serial_chain
from gpgpu.workloads.reduce.host import require_host_memory
from gpgpu.workloads.spec import Cell, Launch


def setup(cell: Cell, device, inputs: dict) -> Launch:
    require_host_memory(cell, device)
    cv2, r = device.cv2, cell.p["radius"]
    image, weights = inputs["image"], inputs["weights"]
    box: dict = {}
    if cell.p["data"] == "integer":
        call = "cv2.sepFilter2D"
        run = lambda: box.update(image=cv2.sepFilter2D(image, -1, weights, weights,  # noqa: E731
                                                        borderType=cv2.BORDER_REPLICATE))
    else:
        call = "cv2.GaussianBlur"
        size = 2 * r + 1
        run = lambda: box.update(image=cv2.GaussianBlur(image, (size, size), r / 3.0,  # noqa: E731
                                                         sigmaY=r / 3.0, borderType=cv2.BORDER_REPLICATE))
    return Launch(run=run, outputs=lambda: {"image": box["image"]},
                  launch_shape={"call": call, "serial_chain": serial_chain(cell)})


IMPLEMENTATIONS = {"library": setup}
