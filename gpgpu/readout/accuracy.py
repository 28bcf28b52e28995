"""The cells whose error is the story: a workload names them in its readout's accuracy_where
(reduce: data=cancelling), and the run and the report list each one's error beside the bound it
was checked against. On ill-conditioned data a plain float32 sum passes a loose bound with a large
error while a compensated one passes a tight bound with a small one: both verified, very different."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from gpgpu.readout import specs


@dataclass(frozen=True)
class AccuracyRow:
    device: str
    workload: str
    variant: str
    problem: str  # the cell's input axes other than the accuracy_where ones
    settings: str  # its other axes (launch, memory)
    max_abs_err: float
    rel_err: float
    tolerance: float
    status: str


def accuracy_rows(run: dict[str, Any]) -> list[AccuracyRow]:
    """Every checked cell matching a workload's accuracy_where, by workload, state, device and error."""
    rows = []
    for workload in specs.workload_order(run):
        where = specs.readout(run, workload).get("accuracy_where") or {}
        if not where:
            continue
        inputs = tuple(specs.summary(run, workload).get("input_axes") or ())
        for c in run["cells"]:
            check = (c.get("detail") or {}).get("check")
            if c["workload"] != workload or not isinstance(check, dict):
                continue
            if all(c["params"].get(k) == v for k, v in where.items()):
                rows.append(AccuracyRow(
                    c["device"], workload, c["variant"], specs.state(run, c, inputs, drop=tuple(where)),
                    specs.state(run, c, drop=inputs), check.get("max_abs_err", 0.0), check.get("rel_err", 0.0),
                    check.get("tolerance", 0.0), c["status"]))
    return sorted(rows, key=lambda r: (r.workload, r.problem, r.device, r.max_abs_err))
