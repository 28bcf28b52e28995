"""JAX (jitted jax.numpy) as a baseline: wall clock around block_until_ready, labelled as such."""

from __future__ import annotations

import os

from gpgpu.backends import missing_extra
from gpgpu.backends.base import Device, DeviceInfo, host_llc_bytes, wall_time
from gpgpu.backends.host import BASELINE_ONLY, cpu_name

TIMER = "wall+block_until_ready"


def _jax():
    # JAX would otherwise reserve 75% of GPU memory at start-up, starving the other backends.
    os.environ.setdefault("XLA_PYTHON_CLIENT_PREALLOCATE", "false")
    import jax

    return jax


def availability() -> str | None:
    try:
        jax = _jax()
    except ImportError:
        return missing_extra("jax", "jax")
    try:
        jax.devices()
    except RuntimeError as exc:
        return f"jax has no usable device: {exc}"
    return None


def open_devices() -> list["JaxDevice"]:
    jax = _jax()
    devices = {}
    for platform_name in ("cpu", "gpu"):
        try:
            for dev in jax.devices(platform_name):
                devices.setdefault((platform_name, dev.id), dev)
        except RuntimeError:
            continue  # that platform is not present
    return [JaxDevice(dev) for dev in devices.values()]


class JaxDevice(Device):
    def __init__(self, dev):
        import jax

        self.jax = jax
        self.dev = dev
        is_cpu = dev.platform == "cpu"
        slug = "jax:cpu" if is_cpu else f"jax:cuda:{dev.id}"
        name = cpu_name() if is_cpu else getattr(dev, "device_kind", str(dev))
        self.info = DeviceInfo(
            slug=slug, backend="jax", name=name, vendor="jax",
            kind="cpu" if is_cpu else "gpu", api_version=f"jax {jax.__version__}",
            driver_version=str(getattr(getattr(dev, "client", None), "platform_version", "")),
            compute_units=os.cpu_count() if is_cpu else None,
            llc_bytes=host_llc_bytes() if is_cpu else None,
            host_memory={"copy": None, **BASELINE_ONLY}, timer=TIMER)

    def put(self, host):
        return self.jax.device_put(host, self.dev)

    def time(self, run) -> float:
        return wall_time(run, self.synchronize)

    def synchronize(self) -> None:
        """run() itself blocks until ready: JAX has no global queue to drain."""
