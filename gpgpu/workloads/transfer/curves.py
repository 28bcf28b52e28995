"""A run's transfer cells as per-device curves: payload bandwidth against size, one line per
(variant, strategy, direction, blocking), each point judged against its cap (caps.judge on the
stored median, the cap the cell stored), beside the device's copy ceiling from the same run; and
the overlap and unified cells as rows. Reads a stored run (harness.results.Results.run / readout
load: a dict with "cells" and "devices"); imports nothing above the workloads layer, so the readout
can call it without naming the workload's axes itself.
"""

from __future__ import annotations

from collections import defaultdict
from typing import Any

from gpgpu.workloads.shared.caps import judge

WORKLOAD = "transfer"
CEILING = "ceiling"


def transfer_curves(run: dict[str, Any]) -> dict[str, dict[str, Any]]:
    """device slug -> {
        "kind": "cpu" | "gpu",
        "lines": [{"variant", "strategy", "direction", "blocking", "points": [point, ...] by size}],
        "copy_roof": [{"working_set_bytes", "payload_gbps"}]   (the run's copy ceiling curve / 2),
        "overlap": [{"bytes", "chunks", "schedule", "serial_s", "overlapped_s", "ratio", "median_s"}],
        "unified": [{"bytes", "touch", "payload_gbps", "median_s", "memory"}],
        "skipped": [{"variant", "params", "reason"}],
    }
    A point: {"bytes", "median_s", "payload_gbps" (bytes / median), "cell_gbps" (the stored GB/s,
    read + written), "cap_gbps", "cap_source", "zero_copy" (the median above its cap: no
    transfer, not a bandwidth), "moves_data" (False where the strategy by design moves nothing),
    "copy_roof_gbps" (payload, at the cell's working set; None without ceilings)}."""
    roofs = copy_roofs(run)
    out: dict[str, dict[str, Any]] = {}
    for cell in run["cells"]:
        if cell["workload"] != WORKLOAD:
            continue
        slug = cell["device"]
        device = out.setdefault(slug, _empty_device(run, slug, roofs.get(slug, [])))
        if cell["status"] == "skipped":
            device["skipped"].append({"variant": cell["variant"], "params": cell["params"], "reason": cell["reason"]})
        elif cell["status"] == "verified" and cell.get("median_s"):
            _add(device, cell, roofs.get(slug, []))
    for device in out.values():
        device["lines"] = [dict(key, points=sorted(points, key=lambda p: p["bytes"]))
                           for key, points in _lines(device.pop("_points"))]
    return out


def copy_roofs(run: dict[str, Any]) -> dict[str, list[dict[str, Any]]]:
    """device -> the copy ceiling's curve in payload GB/s (its fastest sample: a peak), by working set."""
    best: dict[str, dict[int, float]] = defaultdict(dict)
    for cell in run["cells"]:
        if cell["workload"] != CEILING or cell["variant"] != "copy" or cell["status"] != "verified":
            continue
        seconds = cell.get("min_s") or cell.get("median_s")
        moved = (cell.get("bytes_read") or 0) + (cell.get("bytes_written") or 0)
        if not seconds or not moved:
            continue
        ws = int(_shape(cell).get("working_set_bytes") or moved)
        payload = moved / 2 / seconds / 1e9  # a memcpy's payload is half the bytes it reads and writes
        best[cell["device"]][ws] = max(payload, best[cell["device"]].get(ws, 0.0))
    return {slug: [{"working_set_bytes": ws, "payload_gbps": rate} for ws, rate in sorted(points.items())]
            for slug, points in best.items()}


def roof_at(points: list[dict[str, Any]], working_set: int) -> float | None:
    """The copy roof at the largest measured working set not above the cell's (the smallest if none is)."""
    if not points:
        return None
    below = [p for p in points if p["working_set_bytes"] <= working_set]
    return (below[-1] if below else points[0])["payload_gbps"]


def _empty_device(run: dict[str, Any], slug: str, roof: list) -> dict[str, Any]:
    kind = (run.get("devices", {}).get(slug) or {}).get("kind")
    return {"kind": kind, "_points": defaultdict(list), "copy_roof": roof, "overlap": [], "unified": [], "skipped": []}


def _shape(cell: dict[str, Any]) -> dict[str, Any]:
    return (cell.get("detail") or {}).get("launch_shape") or {}


def _add(device: dict[str, Any], cell: dict[str, Any], roof: list) -> None:
    p, shape, median = cell["params"], _shape(cell), cell["median_s"]
    nbytes = p["bytes"]
    if cell["variant"] == "overlap":
        device["overlap"].append({"bytes": nbytes, "chunks": p.get("chunks"), "schedule": p.get("schedule"),
                                  "serial_s": shape.get("serial_s"), "overlapped_s": shape.get("overlapped_s"),
                                  "ratio": shape.get("overlap_ratio"), "median_s": median})
        return
    if cell["variant"] == "unified":
        device["unified"].append({"bytes": nbytes, "touch": p.get("touch"), "payload_gbps": nbytes / median / 1e9,
                                  "median_s": median, "memory": shape.get("memory")})
        return
    cap = shape.get("cap") or {}
    verdict = judge(nbytes, median, cap.get("gbps") or float("inf"))
    key = (cell["variant"], p.get("strategy"), p.get("direction"), p.get("blocking"))
    device["_points"][key].append({
        "bytes": nbytes, "median_s": median, "payload_gbps": verdict.payload_gbps, "cell_gbps": cell.get("gbps"),
        "cap_gbps": cap.get("gbps"), "cap_source": cap.get("source"), "zero_copy": verdict.zero_copy,
        "moves_data": shape.get("moves_data", True),
        "copy_roof_gbps": roof_at(roof, int(shape.get("working_set_bytes") or 2 * nbytes))})


def _lines(points: dict[tuple, list]) -> list[tuple[dict[str, Any], list]]:
    names = ("variant", "strategy", "direction", "blocking")
    return [(dict(zip(names, key)), values) for key, values in sorted(points.items(), key=lambda kv: str(kv[0]))]


def curve_plots(run: dict[str, Any]) -> list:
    """The report's transfer charts: per device and direction, payload GB/s against size, a line
    per strategy (blocking transfers; the library's copies beside them), the cap dashed. A point
    above its cap moved no data (zero-copy): it is left off the line, and the caption says so."""
    from gpgpu.workloads.spec import CurvePlot

    plots = []
    for slug, device in sorted(transfer_curves(run).items()):
        for direction in ("upload", "download"):
            lines, caps, hidden = _direction_lines(device["lines"], direction)
            if not lines:
                continue
            caption = (f"{slug}: payload bytes / median time; dashed: each size's cap ({caps[0][2]} at the "
                       f"smallest)."
                       + (f" Left off as no transfer (above the cap: zero-copy): {', '.join(hidden)}." if hidden
                          else ""))
            cap_line = ("cap", [b for b, _, _ in caps], [g for _, g, _ in caps])
            plots.append(CurvePlot(f"Transfers: {direction} on {slug}", "bytes", "payload GB/s",
                                   [*lines, cap_line], caption, dashed=("cap",)))
    return plots


def _direction_lines(lines: list[dict[str, Any]], direction: str) -> tuple[list, list, list[str]]:
    """(lines as (label, xs, ys), caps as (bytes, gbps, source) by size, labels of zero-copy points)."""
    out, caps, hidden = [], {}, []
    for line in lines:
        if line["direction"] not in (direction, None) or line["blocking"] == "no":
            continue
        label = f"{line['variant']}/{line['strategy']}" if line["variant"] != "bandwidth" else line["strategy"]
        real = [p for p in line["points"] if not p["zero_copy"] and p["moves_data"]]
        hidden += [f"{label} at {p['bytes']} B" for p in line["points"] if p["zero_copy"] or not p["moves_data"]]
        for p in line["points"]:
            if p["cap_gbps"]:
                caps[p["bytes"]] = (p["bytes"], p["cap_gbps"], p["cap_source"])
        if real:
            out.append((label, [p["bytes"] for p in real], [p["payload_gbps"] for p in real]))
    return out, [caps[b] for b in sorted(caps)], hidden
