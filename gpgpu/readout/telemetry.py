"""The NVML readings stored with each cell timed on an NVIDIA GPU (harness/telemetry.py): clocks
against their maxima, power, temperature, energy, and whether the cell was throttled."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from gpgpu.readout import specs


@dataclass(frozen=True)
class TelemetryRow:
    device: str
    cell: str
    state: str
    sm_mhz: str  # min-max against the maximum
    mem_mhz: str
    power_w: str
    temperature_c: str
    energy_mj_per_launch: float | None
    throttled: str


def telemetry_rows(run: dict[str, Any]) -> list[TelemetryRow]:
    rows = []
    for c in run["cells"]:
        t = (c.get("detail") or {}).get("telemetry")
        if not t:
            continue
        per_launch = t.get("energy_per_launch_j")
        rows.append(TelemetryRow(
            c["device"], f"{c['workload']}/{c['variant']}", specs.state(run, c),
            _span(t.get("sm_mhz"), t.get("sm_max_mhz")), _span(t.get("mem_mhz"), t.get("mem_max_mhz")),
            _span(t.get("power_w")), _span(t.get("temperature_c")),
            per_launch * 1e3 if per_launch is not None else None, t.get("throttled") or ""))
    return rows


def throttled(cell: dict[str, Any]) -> str:
    return ((cell.get("detail") or {}).get("telemetry") or {}).get("throttled") or ""


def _span(values: dict[str, float] | None, maximum: float | None = None) -> str:
    if not values:
        return ""
    text = f"{values['min']:.4g}" if values["min"] == values["max"] else f"{values['min']:.4g}-{values['max']:.4g}"
    return f"{text} of {maximum:.4g}" if maximum else text
