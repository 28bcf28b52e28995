"""SciPy (scipy.ndimage) on the host as a peer baseline (extra `peers`), timed by wall clock."""

from __future__ import annotations

import os

from gpgpu.backends import missing_extra
from gpgpu.backends.base import Device, DeviceInfo, host_llc_bytes, wall_time
from gpgpu.backends.numpy import BASELINE_ONLY, cpu_name

TIMER = "wall"


def availability() -> str | None:
    try:
        import scipy.ndimage  # noqa: F401
    except ImportError:
        return missing_extra("peers", "scipy")
    return None


def open_devices(config: dict | None = None) -> list["ScipyDevice"]:
    return [ScipyDevice()]


class ScipyDevice(Device):
    def __init__(self):
        import scipy

        self.info = DeviceInfo(
            slug="scipy:cpu", backend="scipy", name=cpu_name(), vendor="scipy", kind="cpu",
            api_version=f"scipy {scipy.__version__}", driver_version="", compute_units=os.cpu_count(),
            llc_bytes=host_llc_bytes(), host_memory={"copy": None, **BASELINE_ONLY}, timer=TIMER)

    def time(self, run) -> float:
        return wall_time(run, self.synchronize)

    def synchronize(self) -> None:
        """SciPy calls return when done."""
