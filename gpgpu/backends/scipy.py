"""SciPy (scipy.ndimage) on the host as a peer baseline, timed by wall clock."""

from __future__ import annotations

from gpgpu.backends import missing_extra
from gpgpu.backends.host import HostLibraryDevice


def availability() -> str | None:
    try:
        import scipy.ndimage  # noqa: F401
    except ImportError:
        return missing_extra("scipy", "scipy")
    return None


def open_devices() -> list[HostLibraryDevice]:
    import scipy

    return [HostLibraryDevice("scipy", f"scipy {scipy.__version__}")]
