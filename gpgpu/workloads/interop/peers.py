"""The other side of a hand-off, opened once per worker process: a cell's device is one API (the
one whose timer times it), and the API it hands data to is opened here and kept for the process's
later cells (opening a GL context and calibrating its timer costs far more than a cell)."""

from __future__ import annotations

from typing import Any

from gpgpu.errors import Skip, missing_package

_opened: dict[str, Any] = {}


def gl_device(device=None):
    """A GLSL device (its own standalone EGL context): the cell's own device when it is one,
    else the default EGL device, opened once. Skip with the backend's reason where GL is missing."""
    if device is not None and device.info.backend == "glsl":
        return device
    if "gl" not in _opened:
        from gpgpu.backends import glsl

        reason = glsl.availability()
        if reason:
            raise Skip(f"no GL context to hand off to: {reason}")
        _opened["gl"] = glsl.open_devices()[0]
    gl = _opened["gl"]
    gl.make_current()
    return gl


def jax_device(warp_device) -> Any:
    """The JAX device holding the same memory as a Warp device: the CPU for warp:cpu, the GPU of
    the same ordinal for warp:cuda:N."""
    from gpgpu.backends import jax as jax_backend

    reason = jax_backend.availability()
    if reason:
        raise Skip(f"JAX is unavailable: {reason}")
    jax = jax_backend._jax()
    if warp_device.is_cpu:
        return jax.devices("cpu")[0]
    try:
        gpus = jax.devices("gpu")
    except RuntimeError:
        gpus = []
    if warp_device.ordinal >= len(gpus):
        raise Skip(f"JAX sees no GPU {warp_device.ordinal} (jax {jax.__version__} has {len(gpus)}): "
                   f"nothing to share {warp_device.alias}'s memory with")
    return gpus[warp_device.ordinal]


def require_cupy() -> None:
    try:
        import cupy  # noqa: F401
    except ImportError:
        raise Skip(missing_package("cupy", " (pip install cupy-cuda12x on a CUDA machine)")) from None
