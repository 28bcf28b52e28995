"""Plain-text tables of devices and runs (the CLI's output; reports live in gpgpu/report/)."""

from __future__ import annotations

from typing import Any, Iterable

from gpgpu import workloads
from gpgpu.readout.ceilings import cell_rate, device_ceilings, with_fractions
from gpgpu.workloads.axes import format_state


def render(headers: list[str], rows: Iterable[list[Any]]) -> str:
    rows = [["" if v is None else str(v) for v in row] for row in rows]
    widths = [max(len(h), *(len(r[i]) for r in rows)) if rows else len(h) for i, h in enumerate(headers)]
    line = lambda cells: "  ".join(c.ljust(w) for c, w in zip(cells, widths)).rstrip()  # noqa: E731
    return "\n".join([line(headers), line(["-" * w for w in widths]), *(line(r) for r in rows)])


def _size(nbytes: int | None) -> str:
    if not nbytes:
        return ""
    for unit, scale in (("GiB", 2**30), ("MiB", 2**20), ("KiB", 2**10)):
        if nbytes >= scale:
            return f"{nbytes / scale:.0f} {unit}"
    return f"{nbytes} B"


def devices_table(found: dict[str, Any]) -> str:
    rows = []
    for backend, entry in found.items():
        if entry["reason"]:
            rows.append([backend, "unavailable", entry["reason"], "", "", "", "", "", ""])
        for d in entry["devices"]:
            sizes = d.get("max_work_item_sizes") or []
            rows.append([backend, d["slug"], d["name"], d.get("compute_units"),
                         f"{d.get('max_work_group_size')} {tuple(sizes[:3]) if sizes else ''}".strip(),
                         _size(d.get("local_mem_bytes")), d.get("subgroup_width") or "",
                         _size(d.get("global_mem_bytes")), f"{d.get('api_version')} | {d.get('driver_version')}"])
    return render(["backend", "device", "name", "CUs", "max work-group", "local mem", "subgroup",
                   "global mem", "API | driver"], rows)


def _ms(seconds: float | None) -> str:
    if seconds is None:
        return ""
    return f"{seconds * 1e3:.4g}"


def _pct(fraction: float | None) -> str:
    return "" if fraction is None else f"{100 * fraction:.0f}%"


def cells_table(run: dict[str, Any], include_ceilings: bool = False) -> str:
    rows = []
    for c in with_fractions(run):
        if c["workload"] == "ceiling" and not include_ceilings:
            continue
        spec = workloads.get(c["workload"])
        rate = cell_rate(c)
        unit = "GFLOP/s" if c.get("traffic_kind") == "fma" else "GB/s"
        status = c["status"] if c["status"] == "verified" else f"{c['status']}: {c['reason'][:90]}"
        rows.append([c["device"], f"{c['workload']}/{c['variant']}", format_state(spec.axes, c["params"]),
                     _ms(c.get("median_s")), f"{rate:.3g} {unit}" if rate else "",
                     _pct(c.get("ceiling_fraction")), _pct(c.get("best_fraction")),
                     _ms(c.get("e2e_median_s")), status])
    return render(["device", "variant", "state", "median ms", "rate", "% ceiling", "% best",
                   "end-to-end ms", "verified"], rows)


def ceilings_table(run: dict[str, Any]) -> str:
    rows = []
    for slug, kinds in device_ceilings(run).items():
        for kind, c in sorted(kinds.items()):
            unit = "GFLOP/s" if kind == "fma" else "GB/s"
            shape = " ".join(f"{k}={v}" for k, v in c["params"].items() if k != "n")
            rows.append([slug, kind, f"{c['rate']:.4g} {unit}", shape,
                         _size(c["working_set_bytes"]) if kind != "fma" else ""])
    return render(["device", "ceiling", "rate", "best launch shape", "working set"], rows)


def summary_line(run: dict[str, Any]) -> str:
    counts: dict[str, int] = {}
    for c in run["cells"]:
        counts[c["status"]] = counts.get(c["status"], 0) + 1
    parts = ", ".join(f"{v} {k}" for k, v in sorted(counts.items()))
    return f"run {run['id']} ({run['status']}) in {run['database']}: {parts}"


def access_flip_table(run: dict[str, Any]) -> str:
    """Per device, the fastest verified reduce sum at the largest n, and the fastest cell of the
    other access pattern beside it (its rate as a fraction of the winner's): the CPU/GPU flip."""
    cells = [c for c in with_fractions(run) if c["workload"] == "reduce" and c["status"] == "verified"
             and c["params"].get("op") == "sum" and c.get("gbps") and "access" in c["params"]]
    rows = []
    for device in sorted({c["device"] for c in cells}):
        mine = [c for c in cells if c["device"] == device]
        n = max(c["params"]["n"] for c in mine)
        mine = [c for c in mine if c["params"]["n"] == n]
        best = max(mine, key=lambda c: c["gbps"])
        other = [c for c in mine if c["params"]["access"] != best["params"]["access"]]
        loser = max(other, key=lambda c: c["gbps"]) if other else None
        rows.append([device, f"2^{n.bit_length() - 1}", _winner(best), f"{best['gbps']:.4g} GB/s",
                     _pct(best.get("ceiling_fraction")), _winner(loser) if loser else "",
                     f"{loser['gbps']:.4g} GB/s ({loser['gbps'] / best['gbps']:.0%} of winner)" if loser else ""])
    return render(["device", "n", "fastest sum (variant, access)", "rate", "% ceiling",
                   "fastest with the other access", "its rate"], rows)


def _winner(cell: dict[str, Any]) -> str:
    p = cell["params"]
    shape = " ".join(f"{k}={p[k]}" for k in ("local_size", "items_per_thread", "vector_width") if k in p)
    return f"{cell['variant']} {p['access']} ({shape})"


def pivot_tables(run: dict[str, Any], workload: str, row_axis: str, column_axis: str) -> str:
    """Per device, the best verified GB/s of each (row, column) pair over every other axis: for
    blur, variant x radius answers "which memory space wins where"."""
    cells = [c for c in with_fractions(run) if c["workload"] == workload and c["status"] == "verified"
             and c.get("gbps") and column_axis in c["params"]]
    blocks = []
    for device in sorted({c["device"] for c in cells}):
        mine = [c for c in cells if c["device"] == device]
        columns = sorted({c["params"][column_axis] for c in mine})
        best: dict[tuple, dict] = {}
        for c in mine:
            key = (_row_value(c, row_axis), c["params"][column_axis])
            if key not in best or c["gbps"] > best[key]["gbps"]:
                best[key] = c
        rows = []
        for row in sorted({k[0] for k in best}):
            rows.append([row, *(f"{best[(row, col)]['gbps']:.3g}" if (row, col) in best else ""
                                for col in columns)])
        title = f"{device}: {workload} GB/s (best over other axes), {row_axis} x {column_axis}"
        blocks.append(title + "\n" + render([row_axis, *(f"{column_axis}={v}" for v in columns)], rows))
    return "\n\n".join(blocks)


def _row_value(cell: dict[str, Any], axis: str) -> str:
    return cell["variant"] if axis == "variant" else str(cell["params"].get(axis))


def conv2d_pivot_tables(run: dict[str, Any]) -> str:
    """conv2d's variant x mask pivot (best GB/s per pair per device): which memory space wins
    for which mask size and shape. Empty when the run has no verified conv2d cells."""
    return pivot_tables(run, "conv2d", "variant", "mask")
