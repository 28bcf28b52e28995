"""Which devices may be measured at the same time.

Two devices that share hardware disturb each other's timings: PoCL, llvmpipe and warp:cpu all run
on the host's CPU, and OpenCL, GL and Warp on one GPU share its SMs and memory. The device info's
`hardware` key names the physical device a backend drives (every CPU backend: `cpu:<host>`), but
for GPUs it is the model's name, so two identical GPUs share it. Where every device of such a key
reports its PCI bus id, the bus id tells the GPUs apart; where one does not, the whole key stays
one unit, since which GPU that device is cannot be told (serial is the safe guess).

Modes (`gpgpu run --parallel`): `auto` runs units side by side and a unit's devices one after
another; `none` runs every device one after another (the harness's behaviour before parallel
runs); `all` runs every device at once, even on shared hardware, and says so in the provenance.
"""

from __future__ import annotations

from collections import defaultdict
from typing import Any

MODES = ("auto", "none", "all")


def check_mode(mode: str) -> str:
    from gpgpu.errors import GpgpuError

    if mode not in MODES:
        raise GpgpuError(f"--parallel must be one of {', '.join(MODES)}; got {mode!r}")
    return mode


def _bus_id(info: dict[str, Any]) -> str | None:
    return (info.get("features") or {}).get("pci_bus_id") or None


def physical_units(devices: list[dict[str, Any]]) -> dict[str, str]:
    """slug -> the physical unit it runs on: devices with the same unit share hardware."""
    by_hardware: dict[str, list[dict[str, Any]]] = defaultdict(list)
    for info in devices:
        by_hardware[info.get("hardware") or info["slug"]].append(info)
    units = {}
    for hardware, members in by_hardware.items():
        told_apart = all(_bus_id(m) for m in members)
        for m in members:
            units[m["slug"]] = f"{hardware}@{_bus_id(m)}" if told_apart else hardware
    return units


def device_groups(devices: list[dict[str, Any]], mode: str) -> list[list[str]]:
    """Groups of device slugs, in the order given: groups run in parallel, a group's devices
    one after another."""
    slugs = [d["slug"] for d in devices]
    if mode == "none":
        return [slugs] if slugs else []
    if mode == "all":
        return [[s] for s in slugs]
    units = physical_units(devices)
    groups: dict[str, list[str]] = {}
    for slug in slugs:
        groups.setdefault(units[slug], []).append(slug)
    return list(groups.values())


def shared_hardware_warning(devices: list[dict[str, Any]], groups: list[list[str]]) -> str | None:
    """What `all` costs: the devices that ran at once on one unit (None where none did)."""
    units = physical_units(devices)
    group_of = {slug: i for i, group in enumerate(groups) for slug in group}
    clashes: dict[str, set[int]] = defaultdict(set)
    for slug, unit in units.items():
        if slug in group_of:
            clashes[unit].add(group_of[slug])
    shared = {unit: sorted(s for s, u in units.items() if u == unit and s in group_of)
              for unit, seen in clashes.items() if len(seen) > 1}
    if not shared:
        return None
    parts = [f"{', '.join(slugs)} share {unit}" for unit, slugs in sorted(shared.items())]
    return ("devices sharing hardware were measured at the same time (--parallel all): "
            + "; ".join(parts) + ": their timings disturb each other (see each cell's concurrent_with)")
