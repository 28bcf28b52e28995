"""OpenCV on the host as a peer baseline (extra `peers`), timed by wall clock."""

from __future__ import annotations

from gpgpu.backends import missing_extra
from gpgpu.backends.host import HostLibraryDevice


def availability() -> str | None:
    try:
        import cv2  # noqa: F401
    except ImportError:
        return missing_extra("opencv", "opencv-python-headless")
    return None


class OpenCVDevice(HostLibraryDevice):
    def __init__(self):
        import cv2

        self.cv2 = cv2  # the workloads call cv2 through the device they were given
        super().__init__("opencv", f"opencv {cv2.__version__}", f"{cv2.getNumThreads()} threads")


def open_devices() -> list[OpenCVDevice]:
    return [OpenCVDevice()]
