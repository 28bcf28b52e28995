"""NumPy on the host: the reference library, timed by wall clock."""

from __future__ import annotations

import os
import platform

import numpy as np

from gpgpu.backends.base import Device, DeviceInfo, host_llc_bytes, wall_time

TIMER = "wall"
BASELINE_ONLY = {s: "a baseline library call: host-memory strategies apply to kernel backends"
                 for s in ("pinned", "mapped", "zero-copy", "svm")}


def availability() -> str | None:
    return None


def open_devices(config: dict | None = None) -> list["NumpyDevice"]:
    return [NumpyDevice()]


def cpu_name() -> str:
    try:
        for line in open("/proc/cpuinfo"):
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


class NumpyDevice(Device):
    def __init__(self):
        self.info = DeviceInfo(
            slug="numpy:cpu", backend="numpy", name=cpu_name(), vendor="numpy", kind="cpu",
            api_version=f"numpy {np.__version__}", driver_version=platform.python_version(),
            compute_units=os.cpu_count(), llc_bytes=host_llc_bytes(),
            host_memory={"copy": None, **BASELINE_ONLY}, timer=TIMER)

    def time(self, run) -> float:
        return wall_time(run, self.synchronize)

    def synchronize(self) -> None:
        """NumPy calls return when done."""
