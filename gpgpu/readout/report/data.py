"""What the report shows, as plain data drawn from a loaded run (results.load): no drawing, no
markup. Every function takes the run dict and returns rows or small dataclasses, so the content can
be tested without matplotlib or a browser."""

from __future__ import annotations

import statistics
from collections import Counter, defaultdict
from dataclasses import dataclass, field
from typing import Any

from gpgpu import workloads
from gpgpu.backends.base import HOST_MEMORY_STRATEGIES as HOST_MEMORY_ORDER
from gpgpu.readout import specs
from gpgpu.readout.ceilings import (cell_rate, ceiling_curves, device_ceilings, hardware_llc, roof_at, with_fractions,
                                     working_set)
from gpgpu.workloads.common import HOST_MEMORY
from gpgpu.workloads.spec import CurvePlot, Picture

MAX_SERIES = 6  # lines per occupancy panel: beyond that a plot stops being readable


# ---- shared helpers ---------------------------------------------------------------------------
def hardware_of(run: dict[str, Any], slug: str) -> str:
    """The physical device a backend device runs on: cells of one GPU seen through OpenCL, GLSL
    and Warp share it, which is what lets them share a plot."""
    return run["devices"].get(slug, {}).get("hardware") or slug


def measured(run: dict[str, Any]) -> list[dict[str, Any]]:
    """Verified cells of the user's workloads (ceiling cells are roofs, not points)."""
    return [c for c in run["cells"] if c["status"] == "verified" and c["workload"] != workloads.CEILING]


def rate_unit(cell: dict[str, Any]) -> str:
    return "GFLOP/s" if cell.get("traffic_kind") == "fma" else "GB/s"


def problem_key(run: dict[str, Any], cell: dict[str, Any]) -> tuple:
    """What a cell computes, apart from how: cells with equal keys are comparable across backends."""
    axes = specs.problem_axes(run, cell["workload"])
    return tuple((k, cell["params"][k]) for k in axes if k in cell["params"])


def _value_order(value: Any) -> tuple:
    """Numbers by value, shapes like 16x16 by their product, other strings alphabetically."""
    if isinstance(value, (int, float)):
        return (0, value, "")
    text = str(value)
    parts = text.split("x")
    if len(parts) == 2 and all(p.isdigit() for p in parts):
        return (1, int(parts[0]) * int(parts[1]), text)
    return (2, 0, text)


def sort_values(values) -> list:
    return sorted(set(values), key=_value_order)


# ---- roofline ---------------------------------------------------------------------------------
def intensity(cell: dict[str, Any]) -> float | None:
    """Arithmetic intensity in flops per byte of compulsory traffic; None where it has no flops."""
    moved = (cell.get("bytes_read") or 0) + (cell.get("bytes_written") or 0)
    flops = cell.get("flops") or 0
    return flops / moved if flops and moved else None


def achieved_gflops(cell: dict[str, Any]) -> float | None:
    if cell.get("gflops"):
        return cell["gflops"]
    if cell.get("flops") and cell.get("median_s"):
        return cell["flops"] / cell["median_s"] / 1e9
    return None


@dataclass
class Roofs:
    """One backend's measured ceilings on one device: GB/s for read and copy, GFLOP/s for fma."""

    backend: str
    device: str
    read: float | None = None
    copy: float | None = None
    fma: float | None = None
    curve: dict[str, list[tuple[int, float]]] = field(default_factory=dict)  # kind -> (working set, GB/s)
    llc_bytes: int | None = None  # the hardware's last-level cache (ceilings.hardware_llc), for roof_at

    def attainable(self, at_intensity: float, kind: str | None, working_set: int | None = None) -> float | None:
        """min(intensity x bandwidth, fma): the roof over a cell, with the bandwidth of its kind
        (read-only cells under `read`, read+write under `copy`) at its working set where the
        bandwidth curve knows it, else the fixed ceiling."""
        bandwidth = self.copy if kind == "copy" else self.read
        points = self.curve.get("copy" if kind == "copy" else "read") or []
        if working_set is not None and points:
            bandwidth = roof_at([{"working_set_bytes": ws, "rate": r} for ws, r in points], working_set, self.llc_bytes)
        bounds = [b for b in (bandwidth * at_intensity if bandwidth else None, self.fma) if b]
        return min(bounds) if bounds else None


@dataclass
class RooflinePoint:
    backend: str
    device: str
    workload: str
    variant: str
    label: str
    intensity: float
    gflops: float
    kind: str | None
    roof: float | None = None  # attainable GFLOP/s under the cell's own backend's roofs


@dataclass
class Roofline:
    hardware: str
    devices: list[str]
    roofs: list[Roofs] = field(default_factory=list)
    points: list[RooflinePoint] = field(default_factory=list)
    unplaced: int = 0  # verified cells without flops: no intensity, so no place on the plot
    workloads: list[str] = field(default_factory=list)  # the run's workload order (one marker each)


def rooflines(run: dict[str, Any]) -> list[Roofline]:
    """One roofline per physical device, with every backend's roofs and verified cells on it."""
    by_hw: dict[str, Roofline] = {}
    order = specs.workload_order(run)
    for slug in sorted(run["devices"]):
        hw = hardware_of(run, slug)
        by_hw.setdefault(hw, Roofline(hw, [])).devices.append(slug)
    curves = ceiling_curves(run)
    for slug, kinds in sorted(device_ceilings(run).items()):
        roof = Roofs(slug.split(":", 1)[0], slug, *(kinds.get(k, {}).get("rate") for k in ("read", "copy", "fma")),
                     curve={k: [(p["working_set_bytes"], p["rate"]) for p in pts] for k, pts in curves[slug].items()},
                     llc_bytes=hardware_llc(run, hardware_of(run, slug)))
        by_hw.setdefault(hardware_of(run, slug), Roofline(hardware_of(run, slug), [slug])).roofs.append(roof)
    for cell in measured(run):
        line = by_hw.setdefault(hardware_of(run, cell["device"]),
                                Roofline(hardware_of(run, cell["device"]), [cell["device"]]))
        point = _point(run, cell, line.roofs)
        if point is None:
            line.unplaced += 1
        else:
            line.points.append(point)
    for line in by_hw.values():
        line.workloads = order
    return [by_hw[hw] for hw in sorted(by_hw)]


def _point(run: dict[str, Any], cell: dict[str, Any], roofs: list[Roofs]) -> RooflinePoint | None:
    at, gflops = intensity(cell), achieved_gflops(cell)
    if at is None or gflops is None:
        return None
    own = next((r for r in roofs if r.device == cell["device"]), None)
    return RooflinePoint(cell["backend"], cell["device"], cell["workload"], cell["variant"],
                         f"{cell['workload']}/{cell['variant']} {specs.state(run, cell)}", at, gflops,
                         cell.get("traffic_kind"),
                         own.attainable(at, cell.get("traffic_kind"), working_set(cell)) if own else None)


# ---- occupancy curves -------------------------------------------------------------------------
@dataclass
class Series:
    """Throughput along one launch axis with every other axis held fixed."""

    label: str  # the fixed axes that tell this series from its neighbours
    xs: list[Any]
    rates: list[float]
    occupancy: list[float | None]  # theoretical occupancy (0..1) where the device model knows it


@dataclass
class Curve:
    device: str
    workload: str
    variant: str
    axis: str
    unit: str
    series: list[Series]
    dropped: int = 0  # series left out beyond MAX_SERIES

    @property
    def has_occupancy(self) -> bool:
        return any(o is not None for s in self.series for o in s.occupancy)


def occupancy_curves(run: dict[str, Any]) -> list[Curve]:
    """For each (device, workload, variant, launch axis) swept over two or more values: one series
    per combination of the other axes. Biggest working sets first: small problems are
    launch-latency bound and say little about occupancy."""
    groups: dict[tuple, dict[tuple, list[dict]]] = defaultdict(lambda: defaultdict(list))
    launch_axes = {w: specs.axes_with_role(run, w, specs.LAUNCH) for w in {c["workload"] for c in run["cells"]}}
    for cell in measured(run):
        if cell_rate(cell) is None:
            continue
        for axis in launch_axes[cell["workload"]]:
            if axis in cell["params"]:
                rest = tuple((k, v) for k, v in cell["params"].items() if k != axis)
                groups[(cell["device"], cell["workload"], cell["variant"], axis)][rest].append(cell)
    curves = []
    order = lambda kv: (*kv[0][:3], launch_axes[kv[0][1]].index(kv[0][3]))  # noqa: E731
    for (device, workload, variant, axis), by_rest in sorted(groups.items(), key=order):
        swept = [cells for cells in by_rest.values() if len({_hashable(c["params"][axis]) for c in cells}) >= 2]
        if not swept:
            continue
        swept.sort(key=lambda cells: (-_moved(cells[0]), -max(cell_rate(c) for c in cells)))
        series = [_series(run, cells, axis, by_rest) for cells in swept[:MAX_SERIES]]
        curves.append(Curve(device, workload, variant, axis, rate_unit(swept[0][0]), series,
                            max(0, len(swept) - MAX_SERIES)))
    return curves



def _hashable(value: Any) -> Any:
    return tuple(value) if isinstance(value, list) else value


def _moved(cell: dict[str, Any]) -> int:
    return (cell.get("bytes_read") or 0) + (cell.get("bytes_written") or 0)


def _series(run: dict[str, Any], cells: list[dict], axis: str, by_rest: dict[tuple, list[dict]]) -> Series:
    cells = sorted(cells, key=lambda c: _value_order(c["params"][axis]))
    # Label a series by the axes that differ between series; with one series, by its problem size.
    varying = {k for rest in by_rest for k, v in rest if any(dict(o).get(k) != v for o in by_rest)}
    label = specs.state(run, cells[0], tuple(varying) or specs.problem_axes(run, cells[0]["workload"])[:1],
                        drop=(axis,))
    return Series(label or cells[0]["variant"], [c["params"][axis] for c in cells],
                  [cell_rate(c) for c in cells],
                  [(c["detail"].get("occupancy") or {}).get("theoretical_occupancy") for c in cells])


# ---- backend comparison -----------------------------------------------------------------------
@dataclass
class Comparison:
    """Best verified cell per backend for each (hardware, problem) of one workload."""

    workload: str
    backends: list[str]
    rows: list[tuple[str, str, dict[str, dict[str, Any]]]]  # (hardware, problem state, backend -> cell)
    unit: str = "GB/s"


def backend_comparisons(run: dict[str, Any]) -> list[Comparison]:
    best: dict[str, dict[tuple, dict[str, dict]]] = defaultdict(lambda: defaultdict(dict))
    for cell in measured(run):
        rate = cell_rate(cell)
        if rate is None:
            continue
        key = (hardware_of(run, cell["device"]), problem_key(run, cell))
        current = best[cell["workload"]][key].get(cell["backend"])
        if current is None or rate > cell_rate(current):
            best[cell["workload"]][key][cell["backend"]] = cell
    out = []
    order = specs.workload_order(run)
    for workload in sorted(best, key=lambda w: (order.index(w) if w in order else len(order), w)):
        table = best[workload]
        backends = sorted({b for per in table.values() for b in per})
        rows = []
        for (hw, _), per in sorted(table.items(), key=lambda kv: (kv[0][0], _problem_order(kv[0][1]))):
            any_cell = next(iter(per.values()))
            rows.append((hw, specs.state(run, any_cell, specs.problem_axes(run, workload)), per))
        out.append(Comparison(workload, backends, rows, rate_unit(any_cell)))
    return out



def _problem_order(problem: tuple) -> tuple:
    return tuple(_value_order(v) for _, v in problem)


# ---- memory strategies ------------------------------------------------------------------------
@dataclass
class Pivot:
    """Best rate (GB/s, or GFLOP/s for compute-bound cells) of each variant at each value of a memory
    axis, on one device, over the other axes."""

    device: str
    workload: str
    axis: str
    columns: list[Any]
    rows: list[tuple[str, list[float | None]]]
    unit: str = "GB/s"


def memory_pivots(run: dict[str, Any]) -> list[Pivot]:
    out = []
    verified = measured(run)
    present = {c["workload"] for c in verified}
    pivots = [(w, axis) for w in specs.workload_order(run) if w in present
              for axis in specs.readout(run, w).get("pivots", ())]
    for workload, axis in pivots:
        cells = [c for c in verified if c["workload"] == workload and axis in c["params"] and cell_rate(c)]
        for device in sorted({c["device"] for c in cells}):
            mine = [c for c in cells if c["device"] == device]
            columns = sort_values(c["params"][axis] for c in mine)
            best: dict[tuple, float] = {}
            for c in mine:
                key = (c["variant"], c["params"][axis])
                best[key] = max(best.get(key, 0.0), cell_rate(c))
            variants = sorted({v for v, _ in best})
            if len(columns) < 2 and len(variants) < 2:
                continue  # a single number: nothing to compare
            unit = "GFLOP/s" if mine[0].get("traffic_kind") == "fma" else "GB/s"
            out.append(Pivot(device, workload, axis, columns,
                             [(v, [best.get((v, col)) for col in columns]) for v in variants], unit))
    return out


@dataclass
class HostMemoryRow:
    device: str
    label: str  # workload/variant and the axes other than host_memory
    host_memory: str
    kernel_s: float
    end_to_end_s: float


def host_memory_rows(run: dict[str, Any]) -> list[HostMemoryRow]:
    """Kernel time beside end-to-end time (upload + kernel + download) for each strategy."""
    rows = []
    for c in measured(run):
        if c.get("e2e_median_s") and c.get("median_s") and HOST_MEMORY in c["params"]:
            rows.append(HostMemoryRow(c["device"], f"{c['workload']}/{c['variant']} "
                                      f"{specs.state(run, c, drop=(HOST_MEMORY,))}",
                                      str(c["params"][HOST_MEMORY]), c["median_s"], c["e2e_median_s"]))
    return sorted(rows, key=lambda r: (r.device, r.label, r.host_memory))


def host_memory_sweeps(rows: list[HostMemoryRow]) -> tuple[list[str], list[tuple[str, str, dict[str, HostMemoryRow]]]]:
    """The cells measured under two or more strategies, one row per (device, cell): the comparison
    the host_memory axis exists for. Returns the strategies seen and the rows."""
    groups: dict[tuple[str, str], dict[str, HostMemoryRow]] = defaultdict(dict)
    for r in rows:
        groups[(r.device, r.label)][r.host_memory] = r
    swept = [(device, label, per) for (device, label), per in sorted(groups.items()) if len(per) >= 2]
    order = list(HOST_MEMORY_ORDER)
    seen = sorted({hm for _, _, per in swept for hm in per}, key=lambda h: (order.index(h) if h in order else 99, h))
    return seen, swept


def host_memory_summary(rows: list[HostMemoryRow]) -> list[tuple[str, str, int, float, float]]:
    """Per device and strategy: cells, and the median and worst end-to-end / kernel ratio."""
    groups: dict[tuple[str, str], list[float]] = defaultdict(list)
    for r in rows:
        groups[(r.device, r.host_memory)].append(r.end_to_end_s / r.kernel_s)
    return [(device, hm, len(v), statistics.median(v), max(v)) for (device, hm), v in sorted(groups.items())]


def above_roof(run: dict[str, Any]) -> list[dict[str, Any]]:
    """Verified cells faster than their roof at their working set: measurements to doubt."""
    return [c for c in with_fractions(run) if c.get("above_roof") and c["status"] == "verified"]


# ---- correctness ------------------------------------------------------------------------------
@dataclass
class Correctness:
    counts: dict[str, Counter]  # device -> status -> cells
    failed: list[dict[str, Any]]  # failed, timed-out and crashed cells, with their error figures
    skipped: list[tuple[str, int, list[str]]]  # (reason, cells, devices)

    @property
    def statuses(self) -> list[str]:
        order = ["verified", "failed", "timeout", "crashed", "skipped"]
        seen = {s for per in self.counts.values() for s in per}
        return [s for s in order if s in seen] + sorted(seen - set(order))

    def total(self, status: str) -> int:
        return sum(per[status] for per in self.counts.values())


def correctness(run: dict[str, Any]) -> Correctness:
    counts: dict[str, Counter] = defaultdict(Counter)
    skips: dict[str, list[dict]] = defaultdict(list)
    failed = []
    for c in run["cells"]:
        counts[c["device"]][c["status"]] += 1
        if c["status"] == "skipped":
            skips[c["reason"] or "(no reason recorded)"].append(c)
        elif c["status"] != "verified":  # failed, timeout, crashed: error figures, no performance
            failed.append({**c, "error_figures": error_figures(c)})
    grouped = sorted(((why, len(cs), sorted({c["device"] for c in cs})) for why, cs in skips.items()),
                     key=lambda g: (-g[1], g[0]))
    return Correctness(dict(sorted(counts.items())), failed, grouped)


def error_figures(cell: dict[str, Any]) -> dict[str, Any] | None:
    """The check that failed (before or after timing), with its max-abs and relative errors."""
    detail = cell.get("detail") or {}
    for name in ("check_after", "check"):
        check = detail.get(name)
        if isinstance(check, dict) and not check.get("ok", True):
            return {"when": "after timing" if name == "check_after" else "before timing", **check}
    return None


# ---- provenance -------------------------------------------------------------------------------
def provenance_rows(run: dict[str, Any]) -> list[tuple[str, str]]:
    prov = run.get("provenance") or {}
    commit = prov.get("commit") or {}
    commit_text = commit.get("id", "") if isinstance(commit, dict) else str(commit)
    if isinstance(commit, dict) and commit.get("dirty"):
        commit_text += " (uncommitted changes)"
    rows = [("run", f"{run['id']} ({run['status']}) in {run['database']}"),
            ("started / finished", f"{run['started']} / {run.get('finished') or '-'}"),
            ("command", run.get("command") or prov.get("command", "")), ("seed", str(run.get("seed"))),
            ("matrix", str((run.get("matrix") or {}).get("source", ""))),
            ("host", prov.get("host", "")), ("cpu", prov.get("cpu", "")), ("platform", prov.get("platform", "")),
            ("python", prov.get("python", "")), ("commit", commit_text)]
    rows += [(f"package {k}", str(v)) for k, v in sorted((prov.get("packages") or {}).items())]
    rows += [(f"backend {k}", "available" if v is None else str(v))
             for k, v in (prov.get("backends") or {}).items()]
    return rows


DEVICE_FIELDS = ("backend", "name", "hardware", "vendor", "kind", "api_version", "driver_version",
                 "compute_units", "max_work_group_size", "local_mem_bytes", "global_mem_bytes", "timer")


def device_rows(run: dict[str, Any]) -> list[dict[str, Any]]:
    return [{"slug": slug, **{k: info.get(k) for k in DEVICE_FIELDS}, "fingerprint": info.get("fingerprint")}
            for slug, info in sorted(run["devices"].items())]


# ---- baseline ---------------------------------------------------------------------------------
@dataclass
class Ratio:
    key: str
    baseline_s: float
    current_s: float

    @property
    def ratio(self) -> float:
        return self.current_s / self.baseline_s


def baseline_ratios(run: dict[str, Any], baseline: dict[str, Any]) -> tuple[list[Ratio], int, int]:
    """Median time of each cell key verified in both runs (this / baseline: above 1 is slower),
    plus how many keys only one of the runs verified. Noise-aware verdicts are `gpgpu compare`'s."""
    mine = {c["key"]: c for c in run["cells"] if c["status"] == "verified" and c.get("median_s")}
    theirs = {c["key"]: c for c in baseline["cells"] if c["status"] == "verified" and c.get("median_s")}
    shared = sorted(set(mine) & set(theirs))
    ratios = [Ratio(k, theirs[k]["median_s"], mine[k]["median_s"]) for k in shared]
    ratios.sort(key=lambda r: -r.ratio)
    return ratios, len(set(mine) - set(theirs)), len(set(theirs) - set(mine))


# ---- workload pictures ------------------------------------------------------------------------
def curve_plots(run: dict[str, Any]) -> list[tuple[str, CurvePlot]]:
    """(workload, chart) for each chart a workload draws from this run's cells."""
    present = {c["workload"] for c in run["cells"]}
    out: list[tuple[str, CurvePlot]] = []
    for name in specs.workload_order(run):
        if name in present and name in workloads.names():
            out.extend((name, plot) for plot in workloads.get(name).curve_plots(run))
    return out


def pictures(run: dict[str, Any]) -> list[tuple[str, Picture]]:
    """(workload, picture) for each workload's pictures, given the params of its verified cells
    (drawn from the workload's reference, not from the run)."""
    by_workload: dict[str, list[dict]] = defaultdict(list)
    for c in measured(run):
        by_workload[c["workload"]].append(c["params"])
    out: list[tuple[str, Picture]] = []
    for name in specs.workload_order(run):
        if name in by_workload and name in workloads.names():
            out.extend((name, picture) for picture in workloads.get(name).pictures(by_workload[name]))
    return out
