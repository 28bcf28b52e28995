"""Plain-text tables of devices and runs (the CLI's output; the report lives in readout/report/).

Tables are laid out by rich: on a terminal they fit its width, wrapping the long columns (the
cell's state, reasons) instead of running off the edge; in a pipe or a file they take a fixed
width (a row per line) so logs stay greppable. No borders: the first column starts each line, as a grep expects.
Which pivots and contrasts are printed is each workload's declared readout, as stored with the run.
"""

from __future__ import annotations

import io
import os
import sys
from typing import Any, Iterable

from gpgpu import workloads
from gpgpu.readout import specs
from gpgpu.readout.ceilings import NOISY, cell_rate, ceiling_curves, launch_shape, transfer_cap, with_fractions
from gpgpu.readout.telemetry import throttled

WRAP_MIN = 24  # narrowest a folding column gets
PIPE_WIDTH = 10_000  # not on a terminal: one line per row, whatever its length (greppable logs)


def output_width() -> int:
    """The terminal's width on a terminal, else PIPE_WIDTH (COLUMNS overrides both)."""
    if os.environ.get("COLUMNS", "").isdigit():
        return int(os.environ["COLUMNS"])
    if sys.stdout.isatty():
        return os.get_terminal_size(sys.stdout.fileno()).columns
    return PIPE_WIDTH


def render(headers: list[str], rows: Iterable[list[Any]], wrap: tuple[int, ...] = (),
           width: int | None = None) -> str:
    """A borderless table; the columns in `wrap` fold onto more lines when the width is short."""
    from rich.console import Console
    from rich.table import Table
    from rich.text import Text

    table = Table(box=None, pad_edge=False, show_edge=False, header_style="bold", collapse_padding=True)
    for i, header in enumerate(headers):
        if i in wrap:  # takes what the others leave, but never vanishes
            table.add_column(header, overflow="fold", min_width=max(WRAP_MIN, len(header)))
        else:
            table.add_column(header, no_wrap=True, min_width=len(header))
    for row in rows:
        # plain Text: a device named opencl:x:y or a reason with [brackets] is neither emoji nor markup
        table.add_row(*(Text("" if v is None else str(v)) for v in row))
    buffer = io.StringIO()
    Console(file=buffer, width=width or output_width(), color_system=None, highlight=False,
            soft_wrap=False).print(table)
    return "\n".join(line.rstrip() for line in buffer.getvalue().rstrip("\n").splitlines())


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
            group = f"{d.get('max_work_group_size')} {tuple(sizes[:3]) if sizes else ''}".strip()
            rows.append([backend, d["slug"], d["name"], d.get("compute_units") or "",
                         group if d.get("max_work_group_size") else "",
                         _size(d.get("local_mem_bytes")), d.get("subgroup_width") or "",
                         _size(d.get("global_mem_bytes")), f"{d.get('api_version')} | {d.get('driver_version')}"])
    return render(["backend", "device", "name", "CUs", "max work-group", "local mem", "subgroup",
                   "global mem", "API | driver"], rows, wrap=(2, 8))


def peers_table(measured: dict[str, dict[str, Any]]) -> str:
    """clpeak's figures per OpenCL device (kept with the ceilings for later runs)."""
    rows = [[slug, f"{f.get('read_gbps', 0):.4g} GB/s", f"{f.get('fma_gflops', 0):.4g} GFLOP/s", f.get("tool", "")]
            for slug, f in measured.items()]
    return render(["device", "clpeak global bandwidth (best width)", "clpeak single precision (best width)", "how"], rows)


def _ms(seconds: float | None) -> str:
    if seconds is None:
        return ""
    return f"{seconds * 1e3:.4g}"


def _pct(fraction: float | None) -> str:
    return "" if fraction is None else f"{100 * fraction:.0f}%"


def _unit(cell: dict[str, Any]) -> str:
    return "GFLOP/s" if cell.get("traffic_kind") == "fma" else "GB/s"


def above_roof_note(c: dict[str, Any]) -> str:
    """What a cell above its roof is: a figure to doubt, or (a transfer its probe judged above the
    physical cap) no transfer at all."""
    if not transfer_cap(c):
        return f"above its roof of {c['doubt_roof']:.3g}: doubt this figure"
    if launch_shape(c).get("zero_copy"):
        return f"above its cap of {c['doubt_roof']:.3g}: no data crossed, not a bandwidth"
    return f"above its cap of {c['doubt_roof']:.3g}: doubt this figure"


def cells_table(run: dict[str, Any], include_ceilings: bool = False) -> str:
    rows = []
    for c in with_fractions(run):
        if c["workload"] == workloads.CEILING and not include_ceilings:
            continue
        rate = cell_rate(c)
        status = c["status"] if c["status"] == "verified" else f"{c['status']}: {c['reason'][:90]}"
        if c.get("above_roof"):
            status += f" ({above_roof_note(c)})"
        if throttled(c):
            status += f" (throttled: {throttled(c)})"
        rows.append([c["device"], f"{c['workload']}/{c['variant']}", specs.state(run, c),
                     _ms(c.get("median_s")), (f"{rate:.3g} {_unit(c)}" if rate else "") + work_rate(c),
                     _pct(c.get("ceiling_fraction")), _pct(c.get("best_fraction")),
                     _ms(c.get("e2e_median_s")) + (" (< kernel)" if _below_kernel(c) else ""), status])
    return render(["device", "variant", "state", "median ms", "rate", "% ceiling", "% best",
                   "end-to-end ms", "verified"], rows, wrap=(2, 8))


def work_rate(cell: dict[str, Any]) -> str:
    """' (3.54 G interactions/s)': the workload's own unit of work per second, where it has one."""
    work = (cell.get("detail") or {}).get("work")
    if not work or not cell.get("median_s"):
        return ""
    per_s = work["count"] / cell["median_s"]
    scale, prefix = next(((s, p) for s, p in ((1e12, "T"), (1e9, "G"), (1e6, "M"), (1e3, "k")) if per_s >= s),
                         (1.0, ""))
    return f" ({per_s / scale:.3g} {prefix} {work['unit']}/s)".replace("  ", " ")


def _below_kernel(cell: dict[str, Any]) -> bool:
    return bool(((cell.get("detail") or {}).get("end_to_end") or {}).get("below_kernel"))


def ceilings_table(run: dict[str, Any]) -> str:
    """Each device's ceilings: the fixed one of each kind (the best launch shape at the largest
    working set, with its noise and where it came from), then its bandwidth curve."""
    size_axes = specs.problem_axes(run, workloads.CEILING)  # the working set is its own column
    rows = []
    for slug, kinds in ceiling_curves(run).items():
        for kind, points in sorted(kinds.items()):
            fixed = points[-1]
            unit = "GFLOP/s" if kind == "fma" else "GB/s"
            shape = " ".join(f"{k}={v}" for k, v in fixed["params"].items() if k not in size_axes)
            curve = "  ".join(f"{_size(p['working_set_bytes'])}: {p['rate']:.3g}" for p in points[:-1])
            rows.append([slug, kind, f"{fixed['rate']:.4g} {unit}", _noise(fixed), shape,
                         _size(fixed["working_set_bytes"]) if kind != "fma" else "", curve, _origin(fixed),
                         _peer(run, slug, kind)])
    return render(["device", "ceiling", "rate", "noise", "best launch shape", "working set",
                   "smaller working sets (GB/s)", "measured", "clpeak"], rows, wrap=(4, 6))


PEER_FIGURES = {"read": "read_gbps", "fma": "fma_gflops"}


def _peer(run: dict[str, Any], slug: str, kind: str) -> str:
    """clpeak's figure for this kind, where the device was measured by it, and our ratio to it."""
    figures = ((run["devices"].get(slug) or {}).get("peers") or {}).get("clpeak") or {}
    peer = figures.get(PEER_FIGURES.get(kind, ""))
    return f"{peer:.4g}" if peer else ""


def _noise(point: dict[str, Any]) -> str:
    noise = point.get("noise")
    if noise is None:
        return ""
    return f"{noise:.1%}" + (" noisy" if noise > NOISY else "")


def _origin(point: dict[str, Any]) -> str:
    cached = point.get("cached")
    if not cached:
        return "this run"
    hours = cached.get("age_s", 0) / 3600
    age = f"{hours:.1f} h" if hours < 48 else f"{hours / 24:.1f} days"
    return f"cached, {age} old"


def timers_table(run: dict[str, Any]) -> str:
    """Per device: its timer, whether the run's longest cell says it can be trusted, and the
    cells whose times contradict each other."""
    from gpgpu.readout.timers import verdicts

    rows = []
    for v in verdicts(run):
        trust = {True: "trusted", False: "UNTRUSTED", None: "not checked"}[v.trusted]
        rows.append([v.device, v.timer, trust, v.detail, v.impossible or "", v.below_kernel or ""])
    return render(["device", "timer", "check", "against wall clock", "device > wall", "end-to-end < kernel"],
                  rows, wrap=(3,))


def summary_line(run: dict[str, Any]) -> str:
    counts: dict[str, int] = {}
    for c in run["cells"]:
        counts[c["status"]] = counts.get(c["status"], 0) + 1
    parts = ", ".join(f"{v} {k}" for k, v in sorted(counts.items()))
    return f"run {run['id']} ({run['status']}) in {run['database']}: {parts}"


def contrast_tables(run: dict[str, Any]) -> list[str]:
    """For each workload that declares a contrast axis (reduce: access), per device, the fastest
    verified cell at the largest problem and the fastest with another value of that axis beside
    it: the CPU/GPU flips the suite exists to show."""
    blocks = []
    for workload in specs.workload_order(run):
        readout = specs.readout(run, workload)
        if readout.get("contrast"):
            text = contrast_table(run, workload, readout["contrast"], readout.get("contrast_where") or {})
            if text:
                blocks.append(text)
    return blocks


def contrast_table(run: dict[str, Any], workload: str, axis: str, where: dict[str, Any]) -> str:
    size_axis = (specs.problem_axes(run, workload) or ("",))[0]
    cells = [c for c in with_fractions(run) if c["workload"] == workload and c["status"] == "verified"
             and cell_rate(c) and axis in c["params"]
             and all(c["params"].get(k) == v for k, v in where.items())]
    if not cells:
        return ""
    launch = specs.axes_with_role(run, workload, specs.LAUNCH)
    rows = []
    for device in sorted({c["device"] for c in cells}):
        mine = [c for c in cells if c["device"] == device]
        largest = max(c["params"].get(size_axis, 0) for c in mine)
        mine = [c for c in mine if c["params"].get(size_axis, 0) == largest]
        best = max(mine, key=cell_rate)
        other = [c for c in mine if c["params"][axis] != best["params"][axis]]
        loser = max(other, key=cell_rate) if other else None
        lost = (f"{cell_rate(loser):.4g} {_unit(loser)} ({cell_rate(loser) / cell_rate(best):.0%} of winner)"
                if loser else "")
        rows.append([device, specs.format_value(specs.axis_kind(run, workload, size_axis), largest),
                     _winner(best, axis, launch), f"{cell_rate(best):.4g} {_unit(best)}",
                     _pct(best.get("ceiling_fraction")), _winner(loser, axis, launch) if loser else "", lost])
    chosen = " ".join(f"{k}={v}" for k, v in where.items())
    return render(["device", size_axis, f"fastest {workload} {chosen} (variant, {axis})".replace("  ", " "),
                   "rate", "% ceiling", f"fastest with another {axis}", "its rate"], rows, wrap=(2, 5))


def telemetry_table(run: dict[str, Any]) -> str:
    """Clocks, power, temperature and energy of the cells timed on NVIDIA GPUs ('' where none)."""
    from gpgpu.readout.telemetry import telemetry_rows

    rows = [[r.device, r.cell, r.state, r.sm_mhz, r.mem_mhz, r.power_w, r.temperature_c,
             f"{r.energy_mj_per_launch:.3g}" if r.energy_mj_per_launch is not None else "", r.throttled]
            for r in telemetry_rows(run)]
    if not rows:
        return ""
    return ("clocks and power while timed (NVML)\n"
            + render(["device", "cell", "state", "SM MHz", "memory MHz", "power W", "temperature C",
                      "mJ per launch", "throttled"], rows, wrap=(2, 8)))


def accuracy_tables(run: dict[str, Any]) -> list[str]:
    """Per workload that names cells by their accuracy (reduce: data=cancelling), each checked
    cell's error beside its bound, most accurate first."""
    from gpgpu.readout.accuracy import accuracy_rows

    blocks: dict[str, list] = {}
    for r in accuracy_rows(run):
        blocks.setdefault(r.workload, []).append(
            [r.device, r.variant, r.problem, f"{r.max_abs_err:.3g}", f"{r.rel_err:.2g}", f"{r.tolerance:.3g}",
             r.status, r.settings])
    out = []
    for workload, rows in blocks.items():
        where = " ".join(f"{k}={v}" for k, v in (specs.readout(run, workload).get("accuracy_where") or {}).items())
        out.append(f"{workload} accuracy on {where} (error against the float64 reference; each variant's own bound)\n"
                   + render(["device", "variant", "problem", "max abs err", "rel err", "bound", "status", "settings"],
                            rows, wrap=(7,)))
    return out


def _winner(cell: dict[str, Any], axis: str, launch: tuple[str, ...]) -> str:
    p = cell["params"]
    shape = " ".join(f"{k}={p[k]}" for k in launch if k in p)
    return f"{cell['variant']} {p[axis]} ({shape})"


def pivot_tables(run: dict[str, Any], workload: str, row_axis: str, column_axis: str) -> str:
    """Per device, the best verified rate (GB/s, or GFLOP/s for compute-bound cells) of each
    (row, column) pair over every other axis: for blur, variant x radius answers "which memory
    space wins where"."""
    cells = [c for c in with_fractions(run) if c["workload"] == workload and c["status"] == "verified"
             and cell_rate(c) and column_axis in c["params"]]
    blocks = []
    for device in sorted({c["device"] for c in cells}):
        mine = [c for c in cells if c["device"] == device]
        columns = sorted({c["params"][column_axis] for c in mine})
        best: dict[tuple, dict] = {}
        for c in mine:
            key = (_row_value(c, row_axis), c["params"][column_axis])
            if key not in best or cell_rate(c) > cell_rate(best[key]):
                best[key] = c
        rows = []
        for row in sorted({k[0] for k in best}):
            rows.append([row, *(f"{cell_rate(best[(row, col)]):.3g}" if (row, col) in best else ""
                                for col in columns)])
        title = f"{device}: {workload} {_unit(mine[0])} (best over other axes), {row_axis} x {column_axis}"
        blocks.append(title + "\n" + render([row_axis, *(f"{column_axis}={v}" for v in columns)], rows))
    return "\n\n".join(blocks)


def declared_pivot_tables(run: dict[str, Any]) -> list[str]:
    """The variant x axis pivot each workload asks `gpgpu run` / `show` to print (its table_pivot)."""
    out = []
    for workload in specs.workload_order(run):
        axis = specs.readout(run, workload).get("table_pivot")
        text = pivot_tables(run, workload, "variant", axis) if axis else ""
        if text:
            out.append(text)
    return out


def _row_value(cell: dict[str, Any], axis: str) -> str:
    return cell["variant"] if axis == "variant" else str(cell["params"].get(axis))
