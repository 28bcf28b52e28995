"""NumPy on the host: the reference library, timed by wall clock."""

from __future__ import annotations

import platform

import numpy as np

from gpgpu.backends.host import HostLibraryDevice


def availability() -> str | None:
    return None


def open_devices() -> list[HostLibraryDevice]:
    return [HostLibraryDevice("numpy", f"numpy {np.__version__}", platform.python_version())]
