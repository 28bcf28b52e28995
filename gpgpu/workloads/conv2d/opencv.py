"""conv2d peer: cv2.filter2D (a correlation, like ours), ddepth CV_32F, anchor at the centre,
BORDER_REPLICATE (clamp to edge). Masks here are at most 5 x 5, below the 11 x 11 where OpenCV
switches to a DFT, so this is its direct path."""

from __future__ import annotations

from gpgpu.workloads.spec import Cell, Launch


def setup(cell: Cell, device, inputs: dict) -> Launch:
    cv2 = device.cv2
    image, mask = inputs["image"], inputs["mask"]
    box: dict = {}

    def run():
        box["image"] = cv2.filter2D(image, cv2.CV_32F, mask, anchor=(-1, -1), borderType=cv2.BORDER_REPLICATE)

    return Launch(run=run, outputs=lambda: {"image": box["image"]},
                  launch_shape={"call": "cv2.filter2D(CV_32F, BORDER_REPLICATE)"})


IMPLEMENTATIONS = {"library": setup}
