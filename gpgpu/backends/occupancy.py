"""Theoretical occupancy where the device's per-multiprocessor limits are known.

Only NVIDIA sm_90 (H100) is modelled: 64 resident warps, 65536 registers, 228 KiB shared memory
(1 KiB of it reserved per block) and 32 resident blocks per SM; registers are allocated per warp in
units of 256. Elsewhere the kernel's reported resources are stored without a model."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from gpgpu.backends.base import DeviceInfo


@dataclass(frozen=True)
class SMLimits:
    warp_size: int = 32
    max_warps: int = 64
    registers: int = 65536
    register_unit: int = 256
    shared_bytes: int = 228 * 1024
    shared_reserved_per_block: int = 1024
    max_blocks: int = 32


SM90 = SMLimits()


def device_model(info: DeviceInfo) -> SMLimits | None:
    cc = str(info.features.get("compute_capability") or "")
    if cc == "9.0" or "H100" in info.name or "H200" in info.name:
        return SM90
    return None


def theoretical(limits: SMLimits, local_size: int, registers: int | None,
                shared_bytes: int) -> dict[str, Any]:
    """Resident blocks and warps per SM, with the resource that limits them."""
    warps_per_block = math.ceil(local_size / limits.warp_size)
    bounds = {"warps": limits.max_warps // warps_per_block, "blocks": limits.max_blocks}
    if registers:
        per_warp = math.ceil(registers * limits.warp_size / limits.register_unit) * limits.register_unit
        bounds["registers"] = limits.registers // (per_warp * warps_per_block)
    per_block_shared = shared_bytes + limits.shared_reserved_per_block
    bounds["shared"] = limits.shared_bytes // per_block_shared
    limiter = min(bounds, key=bounds.get)
    blocks = bounds[limiter]
    return {
        "theoretical_occupancy": round(blocks * warps_per_block / limits.max_warps, 4),
        "blocks_per_sm": blocks,
        "limited_by": limiter,
        "registers_known": bool(registers),
    }


def describe(info: DeviceInfo, local_size: int, registers: int | None = None,
             shared_bytes: int = 0, **reported: Any) -> dict[str, Any]:
    """Everything stored with a cell about occupancy: what the API reported plus the model."""
    out: dict[str, Any] = {"local_size": local_size, "shared_bytes": shared_bytes, **reported}
    if registers is not None:
        out["registers"] = registers
    limits = device_model(info)
    if limits is not None:
        out.update(theoretical(limits, local_size, registers, shared_bytes))
    return out
