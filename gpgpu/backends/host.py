"""What the library baselines share: the host CPU's name, the host-memory strategies they do not
have, and a device for a library called on the host (NumPy, OpenCV, SciPy), timed by wall clock."""

from __future__ import annotations

import os
import platform

from gpgpu.backends.base import Device, DeviceInfo, host_llc_bytes, wall_time

WALL_TIMER = "wall"
BASELINE_ONLY = {s: "a baseline library call: host-memory strategies apply to kernel backends"
                 for s in ("pinned", "mapped", "zero-copy", "svm")}


def cpu_name() -> str:
    try:
        for line in open("/proc/cpuinfo"):
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


class HostLibraryDevice(Device):
    """A library whose calls run on the host CPU and return when done."""

    def __init__(self, backend: str, api_version: str, driver_version: str = ""):
        self.info = DeviceInfo(
            slug=f"{backend}:cpu", backend=backend, name=cpu_name(), vendor=backend, kind="cpu",
            api_version=api_version, driver_version=driver_version, compute_units=os.cpu_count(),
            llc_bytes=host_llc_bytes(), host_memory={"copy": None, **BASELINE_ONLY}, timer=WALL_TIMER)

    def time(self, run) -> float:
        return wall_time(run, self.synchronize)

    def synchronize(self) -> None:
        """Host library calls return when done."""
