"""PNG plots of the report's data, drawn with matplotlib's Agg canvas.

Figures are built with matplotlib.figure.Figure and rendered through FigureCanvasAgg directly,
never through pyplot: pyplot keeps global state and picks a GUI backend, and a report must render
the same on a headless CI box as on a laptop. Every function returns PNG bytes."""

from __future__ import annotations

import io
import math
from typing import Any

import numpy as np

from gpgpu.readout.report.data import Comparison, Curve, Roofline, sort_values

DPI = 100
# One colour per backend in every plot of a report, so OpenCL is the same blue everywhere.
BACKEND_ORDER = ("opencl", "glsl", "warp", "numpy", "jax", "cupy", "opencv", "scipy")
PALETTE = ("#1f77b4", "#d62728", "#2ca02c", "#7f7f7f", "#9467bd", "#8c564b", "#e377c2", "#17becf",
           "#bcbd22", "#ff7f0e")
# one per workload, in the run's order: as many as the suite has workloads, so none repeats
MARKERS = ("o", "s", "^", "D", "v", "P", "X", "<", ">", "*", "h", "p", "d", "8", "H", "1", "2", "3", "4", "+")
KIND_STYLES = {"read": "-", "copy": "--"}


def backend_colour(backend: str) -> str:
    index = BACKEND_ORDER.index(backend) if backend in BACKEND_ORDER else len(BACKEND_ORDER) + sum(map(ord, backend))
    return PALETTE[index % len(PALETTE)]


def _figure(width: float, height: float):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height), dpi=DPI, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def _png(fig) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    return buf.getvalue()


# ---- roofline ---------------------------------------------------------------------------------
def roofline_png(line: Roofline) -> bytes:
    fig = _figure(10.0, 5.2)
    ax = fig.add_subplot()
    ax.set_xscale("log")
    ax.set_yscale("log")
    lo, hi = _intensity_range(line)
    xs = np.geomspace(lo, hi, 200)
    for roof in line.roofs:
        colour = backend_colour(roof.backend)
        for kind, style in KIND_STYLES.items():
            ys = [roof.attainable(x, kind) for x in xs]
            if getattr(roof, kind) and all(y is not None for y in ys):
                ax.plot(xs, ys, style, color=colour, lw=1.4, label=f"{roof.backend} {kind} roof "
                        f"({getattr(roof, kind):.3g} GB/s" + (f", fma {roof.fma:.3g} GFLOP/s)" if roof.fma else ")"))
        if roof.fma and not (roof.read or roof.copy):
            ax.axhline(roof.fma, color=colour, ls=":", lw=1.4, label=f"{roof.backend} fma roof {roof.fma:.3g} GFLOP/s")
        _cache_roofs(ax, roof, xs, colour)
    for (backend, workload), group in _by_backend_workload(line).items():
        ax.scatter([p.intensity for p in group], [p.gflops for p in group], s=28, alpha=0.8,
                   color=backend_colour(backend), marker=_marker(line, workload),
                   edgecolors="black", linewidths=0.4)
    ax.set_xlim(lo, hi)
    _plain_log_ticks(ax)
    ax.set_xlabel("arithmetic intensity (flop / byte of compulsory traffic)")
    ax.set_ylabel("achieved GFLOP/s")
    ax.set_title(f"roofline: {line.hardware}")
    ax.grid(True, which="both", alpha=0.25)
    handles, labels = ax.get_legend_handles_labels()
    keys = _point_keys(line)
    # outside the axes, the roofs then a colour per backend and a marker per workload (not one entry
    # per pair: a GPU run of every workload in five backends made 60 entries and squashed the axes)
    ax.legend(handles + [h for h, _ in keys], labels + [k for _, k in keys], fontsize=7, ncol=2,
              loc="upper left", bbox_to_anchor=(1.01, 1.0))
    return _png(fig)


def _point_keys(line: Roofline) -> list[tuple[Any, str]]:
    """Legend entries for the cells: each backend's colour (a filled circle) and each workload's
    marker (grey), with their cell counts."""
    from matplotlib.lines import Line2D

    def key(marker: str, colour: str) -> Any:
        return Line2D([], [], ls="", marker=marker, markersize=6, color=colour, markeredgecolor="black",
                      markeredgewidth=0.4)

    order = {b: i for i, b in enumerate(BACKEND_ORDER)}
    backends = sorted({p.backend for p in line.points}, key=lambda b: (order.get(b, len(order)), b))
    workloads = [w for w in line.workloads if any(p.workload == w for p in line.points)]
    count = {name: sum(1 for p in line.points if name in (p.backend, p.workload)) for name in backends + workloads}
    return ([(key("o", backend_colour(b)), f"{b} cells ({count[b]})") for b in backends]
            + [(key(_marker(line, w), "#bbbbbb"), f"{w} ({count[w]})") for w in workloads])


def _cache_roofs(ax, roof, xs, colour: str) -> None:
    """The read bandwidth at the smaller working sets of the curve (cache levels), dotted and
    thinner, labelled by working set: the cache-aware roofline."""
    points = roof.curve.get("read") or []
    for ws, rate in points[:-1]:
        ys = [min(rate * x, roof.fma) if roof.fma else rate * x for x in xs]
        ax.plot(xs, ys, ":", color=colour, lw=0.8, alpha=0.7)
        ax.annotate(f"{_bytes(ws)}", (xs[0], ys[0]), fontsize=6, color=colour, alpha=0.8,
                    xytext=(2, 1), textcoords="offset points")


def _bytes(nbytes: int) -> str:
    for unit, scale in (("GiB", 2**30), ("MiB", 2**20), ("KiB", 2**10)):
        if nbytes >= scale:
            return f"{nbytes / scale:g} {unit}"
    return f"{nbytes} B"


def _plain_log_ticks(ax) -> None:
    """0.5, 2, 30 rather than 5x10^-1: the numbers a reader compares with the tables. Minor ticks
    keep LogFormatter's choice of which to label (only on short axes), in the same plain style."""
    from matplotlib.ticker import FuncFormatter, LogFormatter

    class Plain(LogFormatter):
        def _num_to_string(self, x, vmin, vmax):
            return f"{x:g}"

    for axis in (ax.xaxis, ax.yaxis):
        axis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
        axis.set_minor_formatter(Plain(labelOnlyBase=False, minor_thresholds=(1.5, 0.5)))


def _intensity_range(line: Roofline) -> tuple[float, float]:
    """Span the cells and each roof's ridge point (where bandwidth meets compute), with margin."""
    xs = [p.intensity for p in line.points]
    for roof in line.roofs:
        xs += [roof.fma / bw for bw in (roof.read, roof.copy) if roof.fma and bw]
    if not xs:
        return 0.01, 100.0
    return min(xs) / 4, max(xs) * 4


def _marker(line: Roofline, workload: str) -> str:
    index = line.workloads.index(workload) if workload in line.workloads else len(line.workloads)
    return MARKERS[index % len(MARKERS)]


def _by_backend_workload(line: Roofline) -> dict[tuple[str, str], list]:
    groups: dict[tuple[str, str], list] = {}
    for p in line.points:
        groups.setdefault((p.backend, p.workload), []).append(p)
    return dict(sorted(groups.items()))


# ---- occupancy curves -------------------------------------------------------------------------
def occupancy_png(curves: list[Curve]) -> bytes:
    """One panel per variant (all of one device, workload and axis): throughput per series on the
    left axis, theoretical occupancy (dashed, right axis) where the device model knows it."""
    cols = min(3, len(curves))
    rows = math.ceil(len(curves) / cols)
    fig = _figure(4.2 * cols, 3.2 * rows)
    for i, curve in enumerate(curves):
        ax = fig.add_subplot(rows, cols, i + 1)
        _occupancy_panel(ax, curve)
    return _png(fig)


def _occupancy_panel(ax, curve: Curve) -> None:
    values = sort_values(x for s in curve.series for x in s.xs)
    position = {v: i for i, v in enumerate(values)}
    for s in curve.series:
        ax.plot([position[x] for x in s.xs], s.rates, "o-", ms=4, lw=1.2, label=s.label)
    ax.set_xticks(range(len(values)), [str(v) for v in values], fontsize=7, rotation=30 if len(values) > 6 else 0)
    ax.set_xlabel(curve.axis)
    ax.set_ylabel(curve.unit)
    ax.set_ylim(bottom=0)
    ax.set_title(f"{curve.workload}/{curve.variant}", fontsize=9)
    ax.grid(True, alpha=0.25)
    if curve.has_occupancy:
        twin = ax.twinx()
        for s in curve.series:
            pts = [(position[x], o) for x, o in zip(s.xs, s.occupancy, strict=True) if o is not None]
            twin.plot([x for x, _ in pts], [o for _, o in pts], "s--", color="grey", ms=3, lw=0.8, alpha=0.7)
        twin.set_ylim(0, 1.05)
        twin.set_ylabel("theoretical occupancy (dashed)", fontsize=7)
    ax.legend(fontsize=6, loc="best")


# ---- backend comparison -----------------------------------------------------------------------
MAX_BARS = 12  # problems per chart; the table beside it has every row


def comparison_png(comparison: Comparison, hardware: str) -> bytes | None:
    """Grouped horizontal bars: for each problem, the best rate of each backend on one device."""
    rows = [(problem, per) for hw, problem, per in comparison.rows if hw == hardware]
    if not rows:
        return None
    rows.sort(key=lambda r: -len(r[1]))  # problems that several backends ran say the most
    rows = rows[:MAX_BARS]
    backends = [b for b in comparison.backends if any(b in per for _, per in rows)]
    height = 0.8 / len(backends)
    fig = _figure(8.0, 1.4 + 0.1 * len(rows) * len(backends) + 0.15 * len(rows))
    ax = fig.add_subplot()
    for j, backend in enumerate(backends):
        ys = [i + j * height for i in range(len(rows))]
        rates = [_rate(per.get(backend), comparison.unit) for _, per in rows]
        ax.barh(ys, [r or 0 for r in rates], height=height, color=backend_colour(backend), label=backend)
    ax.set_yticks([i + 0.4 - height / 2 for i in range(len(rows))], [_short(p) for p, _ in rows], fontsize=7)
    ax.invert_yaxis()
    ax.set_xlabel(f"best verified {comparison.unit}")
    ax.set_title(f"{comparison.workload}: best cell per backend on {hardware}", fontsize=10)
    ax.grid(True, axis="x", alpha=0.25)
    ax.legend(fontsize=7)
    return _png(fig)


def _rate(cell: dict[str, Any] | None, unit: str) -> float | None:
    if cell is None:
        return None
    return cell.get("gflops") if unit == "GFLOP/s" else cell.get("gbps")


def _short(text: str, width: int = 60) -> str:
    return text if len(text) <= width else text[: width - 1] + "…"


# ---- workload pictures ------------------------------------------------------------------------
def lines_png(plot) -> bytes:
    """A workload's CurvePlot: log-log lines with markers; reference lines dashed in grey."""
    fig = _figure(6.4, 4.0)
    ax = fig.add_subplot(1, 1, 1)
    for label, xs, ys in plot.lines:
        if label in plot.dashed:
            ax.plot(xs, ys, "--", color="grey", lw=1.0, label=label)
        else:
            ax.plot(xs, ys, "o-", ms=3, lw=1.1, label=label)
    ax.set_xscale("log", base=2)
    ax.set_yscale("log")
    ax.set_xlabel(plot.x_label)
    ax.set_ylabel(plot.y_label)
    ax.grid(True, which="both", alpha=0.25)
    ax.legend(fontsize=6, loc="best")
    return _png(fig)


def panels_png(panels: list[tuple[str, np.ndarray]]) -> bytes:
    """Greyscale images in [0, 1] side by side, each with its label."""
    fig = _figure(2.6 * len(panels), 2.9)
    for i, (title, pixels) in enumerate(panels):
        ax = fig.add_subplot(1, len(panels), i + 1)
        ax.imshow(pixels, cmap="gray", vmin=0.0, vmax=1.0, interpolation="nearest")
        ax.set_title(title, fontsize=8)
        ax.set_axis_off()
    return _png(fig)
