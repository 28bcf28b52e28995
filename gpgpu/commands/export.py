"""`gpgpu export RUN --format json|csv`: a stored run for other tools. JSON holds the run's
provenance, matrix, devices and every cell (raw samples included); CSV holds one row per cell
with its params flattened into `param.<axis>` columns written as the tables write them (`2^29`),
with `param.<axis>.value` beside each axis whose text is not the number (536870912), and the
samples as a JSON list in one column."""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path
from typing import Any

from gpgpu.errors import BadInput, GpgpuError
from gpgpu.harness.results import CELL_COLUMNS
from gpgpu.readout import specs
from gpgpu.readout.ceilings import with_fractions

FORMATS = ("json", "csv")
CSV_COLUMNS = [c for c in CELL_COLUMNS if c not in ("params", "samples", "detail")] + [
    "ceiling_fraction", "best_fraction"]


def render(run: dict[str, Any], fmt: str) -> str:
    if fmt not in FORMATS:
        raise BadInput("export format", fmt, list(FORMATS))
    return to_json(run) if fmt == "json" else to_csv(run)


def to_json(run: dict[str, Any]) -> str:
    keys = ("id", "started", "finished", "status", "command", "seed", "database", "provenance", "matrix", "devices")
    return json.dumps({**{k: run.get(k) for k in keys}, "cells": with_fractions(run)}, indent=1, default=str) + "\n"


def to_csv(run: dict[str, Any]) -> str:
    cells = with_fractions(run)
    axes: list[str] = []
    for c in cells:
        axes.extend(a for a in c["params"] if a not in axes)
    shown = {a: _texts(run, cells, a) for a in axes}
    numeric = [a for a in axes if any(text != str(c["params"].get(a)) for c, text in zip(cells, shown[a])
                                      if a in c["params"])]
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    header = [*CSV_COLUMNS]
    for a in axes:
        header += [f"param.{a}", *([f"param.{a}.value"] if a in numeric else [])]
    writer.writerow([*header, "samples"])
    for i, c in enumerate(cells):
        row = [_value(c.get(k)) for k in CSV_COLUMNS]
        for a in axes:
            row += [shown[a][i], *([_value(c["params"].get(a))] if a in numeric else [])]
        writer.writerow([*row, json.dumps(c.get("samples") or [])])
    return out.getvalue()


def _texts(run: dict[str, Any], cells: list[dict[str, Any]], axis: str) -> list[str]:
    """Each cell's value of the axis as the tables print it (2^29 for a power-of-two axis)."""
    return ["" if axis not in c["params"] else
            specs.format_value(specs.axis_kind(run, c["workload"], axis), c["params"][axis]) for c in cells]


def _value(value: Any) -> Any:
    return "" if value is None else value


def write(text: str, path: str | Path) -> None:
    try:
        Path(path).write_text(text)
    except OSError as exc:
        raise GpgpuError(f"cannot write {path}: {exc.strerror or exc}") from None
