"""Ceilings of a run, the roof over each cell, and each cell's fraction of it, computed when
results are read (nothing here writes).

A device's ceiling cells form, per kind, a bandwidth *curve*: the best verified rate at each
working set measured (32 KiB up to the fixed working set, where the cache levels show). The
*fixed* ceiling of a kind is the curve's point at its largest working set (fma has one size).
A cell is judged against the roof at its own working set (its compulsory bytes): the curve's
rate at the largest measured working set not above the cell's, an upper bound for a memory
hierarchy whose bandwidth falls as the set grows (a cell smaller than every point takes the
smallest). A cell above its roof by more than ABOVE_ROOF_SLACK is a measurement to doubt
(`above_roof`), never silently shown as a fraction over 100%.
"""

from __future__ import annotations

from collections import defaultdict
from typing import Any

from gpgpu import workloads
from gpgpu.workloads.shared.caps import ABOVE_CAP_SLACK

KINDS = ("read", "copy", "fma")
ABOVE_ROOF_SLACK = 0.05  # a cell's median and the roof's are both noisy: 5% before a flag
NOISY = 0.03  # a ceiling whose samples spread more than this is marked noisy


def cell_rate(cell: dict[str, Any]) -> float | None:
    """GB/s for read/copy kinds, GFLOP/s for fma: the figure a ceiling is compared with."""
    return cell.get("gflops") if cell.get("traffic_kind") == "fma" else cell.get("gbps")


def working_set(cell: dict[str, Any]) -> int:
    """Bytes a cell keeps live: what its launch recorded (ceiling cells, whose passes re-stream
    the set), else its compulsory traffic."""
    recorded = launch_shape(cell).get("working_set_bytes")
    return int(recorded) if recorded else (cell.get("bytes_read") or 0) + (cell.get("bytes_written") or 0)


def peak_rate(cell: dict[str, Any]) -> float | None:
    """A ceiling is a peak: its rate from the fastest sample (interference on a shared machine
    only ever slows a sample down), where the run kept it; else from the median."""
    work = cell.get("flops") if cell.get("traffic_kind") == "fma" else (cell.get("bytes_read") or 0) + (
        cell.get("bytes_written") or 0)
    if work and cell.get("min_s"):
        return work / cell["min_s"] / 1e9
    return cell_rate(cell)


def ceiling_curves(run: dict[str, Any]) -> dict[str, dict[str, list[dict[str, Any]]]]:
    """device slug -> kind -> [point], sorted by working set; a point is the best verified
    ceiling cell at that working set: rate (its peak), working_set_bytes, params, noise, samples,
    cached."""
    best: dict[str, dict[str, dict[int, dict]]] = defaultdict(lambda: defaultdict(dict))
    for cell in run["cells"]:
        if cell["workload"] != workloads.CEILING or cell["status"] != "verified":
            continue
        rate, ws = peak_rate(cell), working_set(cell)
        current = best[cell["device"]][cell["variant"]].get(ws)
        if rate and (current is None or rate > current["rate"]):
            best[cell["device"]][cell["variant"]][ws] = {
                "rate": rate, "working_set_bytes": ws, "params": cell["params"],
                "noise": cell.get("rel_noise"), "samples": cell.get("n_samples"),
                "cached": (cell.get("detail") or {}).get("cached")}
    return {slug: {kind: [points[ws] for ws in sorted(points)] for kind, points in kinds.items()}
            for slug, kinds in best.items()}


def device_ceilings(run: dict[str, Any]) -> dict[str, dict[str, dict[str, Any]]]:
    """device slug -> kind -> the fixed ceiling (the curve's largest working set)."""
    return {slug: {kind: points[-1] for kind, points in kinds.items()} for slug, kinds in ceiling_curves(run).items()}


def roof_at(points: list[dict[str, Any]], ws: int, llc_bytes: int | None = None) -> float | None:
    """The curve's rate at the largest working set not above `ws` (the smallest if all are). Past
    the last-level cache (`llc_bytes`, where known) every set streams from memory, so a set there
    is judged against the fastest point past it, the fixed set's included: on the H200 the 128 MiB
    point (one short launch shape) read 3.2 TB/s, the 1 GiB fixed read 4.29, and a 512 MiB reduce
    4.12 was "above its roof"."""
    if not points:
        return None
    if llc_bytes and ws > llc_bytes:
        memory = [p["rate"] for p in points if p["working_set_bytes"] > llc_bytes]
        if memory:
            return max(memory)
    below = [p for p in points if p["working_set_bytes"] <= ws]
    return (below[-1] if below else points[0])["rate"]


def hardware_llc(run: dict[str, Any], hardware: str) -> int | None:
    """The largest last-level cache any backend reports for this hardware: NVIDIA's OpenCL reports
    4 MiB for the H200, CuPy its 60 MiB L2, GL none."""
    sizes = [int(d.get("llc_bytes") or 0) for slug, d in run["devices"].items()
             if (d.get("hardware") or slug) == hardware]  # a device without a hardware key is its own
    return max(sizes, default=0) or None


def hardware_ceilings(run: dict[str, Any]) -> dict[str, dict[str, dict[str, Any]]]:
    """hardware key -> kind -> the best fixed ceiling over every backend driving that hardware."""
    per_device = device_ceilings(run)
    best: dict[str, dict[str, dict[str, Any]]] = defaultdict(dict)
    for slug, kinds in per_device.items():
        hardware = run["devices"].get(slug, {}).get("hardware", slug)
        for kind, ceiling in kinds.items():
            current = best[hardware].get(kind)
            if current is None or ceiling["rate"] > current["rate"]:
                best[hardware][kind] = {**ceiling, "device": slug}
    return dict(best)


def launch_shape(cell: dict[str, Any]) -> dict[str, Any]:
    """What the cell's launch recorded (empty where it recorded nothing)."""
    return (cell.get("detail") or {}).get("launch_shape") or {}


def transfer_cap(cell: dict[str, Any]) -> float | None:
    """A transfer's physical cap in the table's GB/s (read + write: twice the payload), where its
    launch recorded one (workloads/shared/caps.py: the transfer cells, interop's image round trips). The
    kernel roofs (a shader's copy ceiling on llvmpipe: 2 GB/s beside a 47 GB/s host memcpy) do not
    bound a copy the API makes on the host."""
    cap = (launch_shape(cell).get("cap") or {}).get("gbps")
    return 2 * float(cap) if cap else None


def cap_exceeded(cell: dict[str, Any], rate: float | None, cap: float) -> bool:
    """The setup's own verdict (a transfer's probe, launch_shape["zero_copy"]) where it made one,
    else the rate against the cap with the slack caps.py allows a cap measured on a shared host."""
    verdict = launch_shape(cell).get("zero_copy")
    if verdict is not None:
        return bool(verdict)
    return bool(rate and rate > cap * (1 + ABOVE_CAP_SLACK))


def with_fractions(run: dict[str, Any]) -> list[dict[str, Any]]:
    """The run's cells with `roof` (own backend's, at the cell's working set), `ceiling_fraction`
    (rate over that roof), `best_fraction` (over the best roof any backend of the same hardware
    reached at that working set), `above_roof` (a measurement to doubt) and `doubt_roof` (the roof
    it is above: its own backend's, or the best of its hardware where its backend has none). A
    transfer cell's roof is its physical cap (transfer_cap), and its setup's verdict flags it."""
    curves = ceiling_curves(run)
    by_hardware: dict[str, list[str]] = defaultdict(list)
    for slug in curves:
        by_hardware[run["devices"].get(slug, {}).get("hardware", slug)].append(slug)
    llcs = {hardware: hardware_llc(run, hardware) for hardware in
            {d.get("hardware") or slug for slug, d in run["devices"].items()} | set(by_hardware)}
    out = []
    for cell in run["cells"]:
        rate, kind = cell_rate(cell), cell.get("traffic_kind")
        ws = working_set(cell)
        hardware = run["devices"].get(cell["device"], {}).get("hardware", cell["device"])
        llc = llcs.get(hardware)
        own = roof_at(curves.get(cell["device"], {}).get(kind, []), ws, llc)
        wide = max((r for r in (roof_at(curves[s].get(kind, []), ws, llc) for s in by_hardware.get(hardware, ()))
                    if r), default=None)
        roof = own or wide
        above = bool(rate and roof and cell["workload"] != workloads.CEILING and rate > roof * (1 + ABOVE_ROOF_SLACK))
        cap = transfer_cap(cell)
        if cap is not None:  # a transfer is the host's or the driver's copy, not a kernel: its cap is its roof
            own = wide = roof = cap
            above = cap_exceeded(cell, rate, cap)
        out.append({**cell,
                    "roof": own,
                    "ceiling_fraction": rate / own if rate and own else None,
                    "best_fraction": rate / wide if rate and wide else None,
                    "above_roof": above, "doubt_roof": roof if above else None})
    return out
