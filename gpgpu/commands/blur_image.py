"""`gpgpu blur IN OUT --sigma S`: blur a real image on a chosen backend, variant and device, and
check every channel against the float64 NumPy reference."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from gpgpu import backends, workloads
from gpgpu.errors import BadInput, GpgpuError
from gpgpu.workloads.spec import Cell

MAX_RADIUS = 32


@dataclass
class ChannelResult:
    name: str
    max_abs_err: float
    tolerance: float
    ok: bool


def weights_for(sigma: float) -> tuple[int, np.ndarray]:
    """radius = ceil(3 sigma) (at most 32), Gaussian weights normalised in float64."""
    if not (math.isfinite(sigma) and sigma > 0):
        raise GpgpuError(f"--sigma takes a positive finite number up to {MAX_RADIUS / 3:.2f}, got {sigma}")
    radius = math.ceil(3 * sigma)
    if radius > MAX_RADIUS:
        raise GpgpuError(f"--sigma {sigma} needs radius {radius}; valid: sigma <= {MAX_RADIUS / 3:.2f}")
    k = np.arange(-radius, radius + 1, dtype=np.float64)
    w = np.exp(-0.5 * (k / sigma) ** 2)
    return radius, w / w.sum()


def open_device(backend: str | None, device_slug: str | None):
    """The device to blur on: the named backend's (and device's), or without --backend the first
    kernel backend available here (OpenCL can be missing, or unable to build on this CPU)."""
    if backend is None:
        reasons = {name: backends.availability(name) for name in backends.KERNEL_BACKENDS}
        usable = [name for name, why in reasons.items() if why is None]
        if not usable:
            raise GpgpuError("no kernel backend is available: " + "; ".join(f"{n}: {w}" for n, w in reasons.items()))
        backend = usable[0]
    reason = backends.availability(backend)
    if reason:
        raise GpgpuError(f"backend {backend} is unavailable: {reason}")
    devices = backends.module(backend).open_devices()
    if device_slug is None:
        return devices[0]
    for device in devices:
        if device.info.slug == device_slug:
            return device
    raise BadInput("device", device_slug, [d.info.slug for d in devices])


def channel_cell(variant: str, device, side: int, radius: int) -> Cell:
    """The blur cell of one channel: the spec's axis defaults, at this size and radius."""
    spec = workloads.get("blur")
    params = {name: spec.axes[name].default[0] for name in spec.variant_axes(variant)}
    params.update(size=side, radius=radius)
    return Cell("blur", variant, device.info.slug, tuple(params.items()))


def blur_channel(channel: np.ndarray, weights: np.ndarray, radius: int, device, variant: str):
    """One float32 channel through the workload's implementation, checked by the workload's own
    check against the float64 reference. The image is padded to a square by edge replication,
    which leaves a clamp-to-edge blur of the original pixels unchanged."""
    h, w = channel.shape
    side = max(h, w)
    square = np.pad(channel, ((0, side - h), (0, side - w)), mode="edge")
    spec = workloads.get("blur")
    cell = channel_cell(variant, device, side, radius)
    inputs = {"image": np.ascontiguousarray(square, np.float32), "weights": weights.astype(np.float32),
              "weights64": weights}
    launch = spec.setup_for(variant, device.info.backend)(cell, device, inputs)
    launch.run()
    device.synchronize()
    got = launch.outputs()["image"]
    del launch, inputs  # the device's copies: the check needs only the input and the result
    # checked a strip of rows at a time: no float64 copy of a photograph-sized channel
    check = spec.check_in_strips(cell, np.ascontiguousarray(square, np.float32), weights, got)
    return got[:h, :w], check


def blur_picture(pixels: np.ndarray, sigma: float, device, variant: str):
    """Every channel blurred and checked; returns the blurred pixels (in the input's dtype:
    integers are blurred as value / max in float32 and rounded back) and per-channel errors.
    One channel is float32 at a time, so a photograph costs its own bytes plus a few channels."""
    radius, weights = weights_for(sigma)
    workloads.get("blur").variant(variant)  # an unknown variant fails before any work
    scale = float(np.iinfo(pixels.dtype).max) if np.issubdtype(pixels.dtype, np.integer) else None
    out = np.empty_like(pixels)
    checks = []
    for c in range(pixels.shape[2]):
        channel = pixels[:, :, c].astype(np.float32) / scale if scale else pixels[:, :, c]
        blurred, check = blur_channel(channel, weights, radius, device, variant)
        checks.append(ChannelResult(str(c), check.max_abs_err, check.tolerance, check.ok))
        out[:, :, c] = np.rint(np.clip(blurred, 0.0, 1.0) * scale) if scale else blurred
    return out, checks


# integer formats OIIO reads as value / max: one step of the stored integer, in those units
LSB = {"uint8": 1 / 255, "uint16": 1 / 65535}


def error_text(checks: list[ChannelResult], stored_format: str) -> str:
    """The worst channel's error against its tolerance; for integer formats also in steps of the
    stored value (LSBs), which is what the written file can be off by after rounding."""
    worst = max(checks, key=lambda c: c.max_abs_err / c.tolerance if c.tolerance else c.max_abs_err)
    text = f"max abs err {worst.max_abs_err:.3g}, tolerance {worst.tolerance:.3g}"
    step = LSB.get(stored_format)
    if step:
        lsb = worst.max_abs_err / step  # rounding both sides moves them at most one step further apart
        text += (f"; {lsb:.3g} {stored_format} LSB before rounding, so the written values are within "
                 f"{math.floor(lsb) + 1 if lsb else 0} LSB of the rounded reference")
    return text
