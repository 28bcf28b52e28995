"""Backend registry: names in priority order, imported lazily so a missing extra costs nothing.
A backend is a module gpgpu/backends/<name>.py (availability(), open_devices()); plugins
(gpgpu.plugins) may register more with register()."""

from __future__ import annotations

import importlib
from types import ModuleType

from gpgpu.errors import BadInput, missing_package

# Kernel languages first, then the baselines they are compared with. Lists: register() adds.
BACKENDS = ["opencl", "glsl", "warp", "jax", "numpy", "cupy", "opencv", "scipy"]
KERNEL_BACKENDS = ["opencl", "glsl", "warp"]
_registered: dict[str, ModuleType] = {}


def register(name: str, backend: ModuleType, kernel: bool = True) -> None:
    """Add a backend module from outside this package (a plugin's); `kernel` backends get the
    per-device ceilings and the kernel-device contract."""
    _registered[name] = backend
    if name not in BACKENDS:
        BACKENDS.append(name)
    if kernel and name not in KERNEL_BACKENDS:
        KERNEL_BACKENDS.append(name)
EXTRA_FOR = {"opencl": "opencl", "glsl": "glsl", "warp": "warp", "jax": "jax", "numpy": "", "cupy": "",
             "opencv": "peers", "scipy": ""}


def module(name: str) -> ModuleType:
    if name not in BACKENDS:
        raise BadInput("backend", name, list(BACKENDS))
    if name in _registered:
        return _registered[name]
    return importlib.import_module(f"gpgpu.backends.{name}")


def availability(name: str) -> str | None:
    """None when the backend can be used here, else the reason it cannot."""
    try:
        return module(name).availability()
    except Exception as exc:  # a broken install must read as a reason, not a traceback
        return f"{type(exc).__name__}: {exc}"


def missing_extra(name: str, package: str) -> str:
    extra = EXTRA_FOR.get(name)
    hint = f"pip install 'gpgpu-bench[{extra}]'" if extra else f"pip install {package}"
    return missing_package(package, f" ({hint})")
