"""The workload specs as a stored run recorded them (axes with kinds and roles, problem axes,
readout pivots), so tables and reports of an old run read the way the run was made, whatever the
code says today. Runs recorded before specs were stored fall back to today's registry."""

from __future__ import annotations

from functools import lru_cache
from typing import Any

from gpgpu import workloads
from gpgpu.errors import BadInput
from gpgpu.workloads.axes import format_kind

LAUNCH, MEMORY = "launch", "memory"


@lru_cache(maxsize=None)
def current_summary(workload: str) -> dict[str, Any] | None:
    """Today's summary of a workload (None when this gpgpu has no such workload)."""
    try:
        return workloads.get(workload).summary()
    except BadInput:
        return None


def summary(run: dict[str, Any], workload: str) -> dict[str, Any]:
    """The spec summary stored with the run, else today's, else an empty one."""
    stored = ((run.get("provenance") or {}).get("specs") or {}).get(workload)
    return stored or current_summary(workload) or {"axes": {}, "problem_axes": [], "input_axes": [],
                                                   "variants": {}, "readout": {}}


def workload_order(run: dict[str, Any]) -> list[str]:
    """Workloads in the order the run's code declared them (its stored specs), then today's."""
    stored = list(((run.get("provenance") or {}).get("specs") or {}))
    return [w for w in stored if w != workloads.CEILING] + [w for w in workloads.names() if w not in stored]


def axis_kind(run: dict[str, Any], workload: str, axis: str) -> str | None:
    return summary(run, workload)["axes"].get(axis, {}).get("kind")


def axes_with_role(run: dict[str, Any], workload: str, role: str) -> tuple[str, ...]:
    return tuple(n for n, a in summary(run, workload)["axes"].items() if a.get("role") == role)


def problem_axes(run: dict[str, Any], workload: str) -> tuple[str, ...]:
    return tuple(summary(run, workload).get("problem_axes", ()))


def readout(run: dict[str, Any], workload: str) -> dict[str, Any]:
    return summary(run, workload).get("readout") or {}


def format_value(kind: str | None, value: object) -> str:
    """`2^20` for pow2 axes (and count axes at a power of two), the value itself otherwise."""
    return format_kind(kind, value)


def state(run: dict[str, Any], cell: dict[str, Any], axes: tuple[str, ...] | None = None,
          drop: tuple[str, ...] = ()) -> str:
    """`n=2^14 op=sum` over the given axes of the cell (default: all), in the cell's order."""
    kinds = summary(run, cell["workload"])["axes"]
    names = [k for k in cell["params"] if (axes is None or k in axes) and k not in drop]
    return " ".join(f"{k}={format_value(kinds.get(k, {}).get('kind'), cell['params'][k])}" for k in names)

