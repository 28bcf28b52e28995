"""Backend registry: names in priority order, imported lazily so a missing extra costs nothing."""

from __future__ import annotations

import importlib
from types import ModuleType

from gpgpu.errors import BadInput

# Kernel languages first, then the baselines they are compared with.
BACKENDS = ("opencl", "glsl", "warp", "jax", "numpy", "cupy", "opencv", "scipy")
KERNEL_BACKENDS = ("opencl", "glsl", "warp")
EXTRA_FOR = {"opencl": "opencl", "glsl": "glsl", "warp": "warp", "jax": "jax", "numpy": "", "cupy": "",
             "opencv": "peers", "scipy": "peers"}


def module(name: str) -> ModuleType:
    if name not in BACKENDS:
        raise BadInput("backend", name, list(BACKENDS))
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
    return f"{package} is not installed ({hint})"
