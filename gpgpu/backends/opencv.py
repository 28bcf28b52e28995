"""OpenCV on the host as a peer baseline (extra `peers`), timed by wall clock."""

from __future__ import annotations

import os

from gpgpu.backends import missing_extra
from gpgpu.backends.base import Device, DeviceInfo, host_llc_bytes, wall_time
from gpgpu.backends.numpy import BASELINE_ONLY, cpu_name

TIMER = "wall"


def availability() -> str | None:
    try:
        import cv2  # noqa: F401
    except ImportError:
        return missing_extra("peers", "opencv-python-headless")
    return None


def open_devices(config: dict | None = None) -> list["OpenCVDevice"]:
    return [OpenCVDevice()]


class OpenCVDevice(Device):
    def __init__(self):
        import cv2

        self.cv2 = cv2
        self.info = DeviceInfo(
            slug="opencv:cpu", backend="opencv", name=cpu_name(), vendor="opencv", kind="cpu",
            api_version=f"opencv {cv2.__version__}", driver_version=f"{cv2.getNumThreads()} threads",
            compute_units=os.cpu_count(), llc_bytes=host_llc_bytes(),
            host_memory={"copy": None, **BASELINE_ONLY}, timer=TIMER)

    def time(self, run) -> float:
        return wall_time(run, self.synchronize)

    def synchronize(self) -> None:
        """OpenCV calls return when done."""
