"""Ceilings of a run, and each cell's fraction of the ceiling of its kind, computed when results
are read (nothing here writes)."""

from __future__ import annotations

from collections import defaultdict
from typing import Any

from gpgpu import workloads

KINDS = ("read", "copy", "fma")


def cell_rate(cell: dict[str, Any]) -> float | None:
    """GB/s for read/copy kinds, GFLOP/s for fma: the figure a ceiling is compared with."""
    return cell.get("gflops") if cell.get("traffic_kind") == "fma" else cell.get("gbps")


def device_ceilings(run: dict[str, Any]) -> dict[str, dict[str, dict[str, Any]]]:
    """device slug -> kind -> best verified ceiling cell (rate, launch shape)."""
    best: dict[str, dict[str, dict[str, Any]]] = defaultdict(dict)
    for cell in run["cells"]:
        if cell["workload"] != workloads.CEILING or cell["status"] != "verified":
            continue
        rate = cell_rate(cell)
        kind = cell["variant"]
        current = best[cell["device"]].get(kind)
        if rate and (current is None or rate > current["rate"]):
            best[cell["device"]][kind] = {"rate": rate, "params": cell["params"],
                                         "working_set_bytes": cell["bytes_read"]}
    return dict(best)


def hardware_ceilings(run: dict[str, Any]) -> dict[str, dict[str, dict[str, Any]]]:
    """hardware key -> kind -> the best ceiling over every backend driving that hardware."""
    per_device = device_ceilings(run)
    best: dict[str, dict[str, dict[str, Any]]] = defaultdict(dict)
    for slug, kinds in per_device.items():
        hardware = run["devices"].get(slug, {}).get("hardware", slug)
        for kind, ceiling in kinds.items():
            current = best[hardware].get(kind)
            if current is None or ceiling["rate"] > current["rate"]:
                best[hardware][kind] = {**ceiling, "device": slug}
    return dict(best)


def with_fractions(run: dict[str, Any]) -> list[dict[str, Any]]:
    """The run's cells with `ceiling_fraction` (own backend) and `best_fraction` (device-wide)."""
    own, wide = device_ceilings(run), hardware_ceilings(run)
    out = []
    for cell in run["cells"]:
        rate, kind = cell_rate(cell), cell.get("traffic_kind")
        hardware = run["devices"].get(cell["device"], {}).get("hardware", cell["device"])
        own_c = own.get(cell["device"], {}).get(kind)
        wide_c = wide.get(hardware, {}).get(kind)
        out.append({**cell,
                    "ceiling_fraction": rate / own_c["rate"] if rate and own_c else None,
                    "best_fraction": rate / wide_c["rate"] if rate and wide_c else None})
    return out
