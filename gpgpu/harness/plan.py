"""A run's plan: the cells each device measures, in order, and the cells recorded as skipped
without measuring, from one expansion of the matrix. The plan is stored with the run, so a resume
replays exactly what was planned (whatever the matrix file or the code says by then) and can
extend it to a device that was not there at the start."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from gpgpu import backends, workloads
from gpgpu.backends.base import DeviceInfo
from gpgpu.errors import GpgpuError
from gpgpu.harness.matrix import Matrix, Selection, expand_all, planned_skips
from gpgpu.workloads import ceiling
from gpgpu.workloads.spec import Cell


@dataclass
class Plan:
    cells: dict[str, list[Cell]] = field(default_factory=dict)  # device slug -> cells, in order
    skips: dict[str, str] = field(default_factory=dict)  # cell key -> reason (not measured)

    def total(self) -> int:
        return sum(len(c) for c in self.cells.values())

    def as_dict(self) -> dict[str, Any]:
        return {"cells": {slug: [[c.workload, c.variant, [list(kv) for kv in c.params]] for c in cells]
                          for slug, cells in self.cells.items()},
                "skips": dict(self.skips)}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> "Plan":
        cells = {slug: [Cell(w, v, slug, tuple(tuple(kv) for kv in params)) for w, v, params in rows]
                 for slug, rows in data.get("cells", {}).items()}
        return cls(cells, dict(data.get("skips", {})))

    def extend(self, other: "Plan") -> None:
        """Add the devices of `other` this plan does not have yet."""
        for slug, cells in other.cells.items():
            self.cells.setdefault(slug, cells)
        for key, why in other.skips.items():
            self.skips.setdefault(key, why)


def build(matrix: Matrix, selection: Selection, devices: list[dict[str, Any]], with_ceilings: bool) -> Plan:
    """Expand the matrix once for these devices: cells per device (ceilings first, since every
    cell's fraction needs them; cells sharing inputs back to back) and every planned skip."""
    slugs = [d["slug"] for d in devices]
    selection.fingerprints = {d["slug"]: d["fingerprint"] for d in devices if d.get("fingerprint")}  # `tuned`
    selection.validate(matrix, slugs)
    expansion = expand_all(matrix, slugs, selection)
    if not expansion.cells:
        raise GpgpuError("the matrix and filters select no cells on the devices here: "
                         + (", ".join(slugs) or "(no devices)"))
    plan = Plan(skips=dict(expansion.sweep_skips))
    for info in devices:
        mine = by_inputs([c for c in expansion.cells if c.device == info["slug"]])
        if not mine:
            continue
        if with_ceilings and info["backend"] in backends.KERNEL_BACKENDS:
            ceilings = ceiling.cells_for(DeviceInfo.from_dict(info), largest_working_set(mine))
            mine = by_inputs(ceilings) + mine
        plan.cells[info["slug"]] = mine
    all_cells = [c for cells in plan.cells.values() for c in cells]
    ignored = {d["slug"]: d.get("ignored_axes", {}) for d in devices}
    plan.skips.update(planned_skips(all_cells, ignored))
    plan.skips.update(invalid_combinations(all_cells))
    return plan


def invalid_combinations(cells: list[Cell]) -> dict[str, str]:
    """Cells whose axes cannot go together (Workload.invalid): cell key -> the reason."""
    found = {}
    for c in cells:
        reason = workloads.get(c.workload).invalid(c)
        if reason:
            found[c.key()] = reason
    return found


def largest_working_set(cells: list[Cell]) -> int | None:
    """The most bytes any of the cells keeps live (its compulsory traffic, as the readout judges
    it); None where a cell's traffic cannot be computed (then every ceiling is planned)."""
    most = 0
    for c in cells:
        try:
            traffic = workloads.get(c.workload).traffic(c)
        except Exception:  # noqa: BLE001 - a cell the plan cannot size: measure every roof
            return None
        most = max(most, traffic.bytes_read + traffic.bytes_written)
    return most


def by_inputs(cells: list[Cell]) -> list[Cell]:
    """Cells sharing inputs run back to back: inputs are drawn once per device, and the cells a
    ratio compares (variants of one problem) are measured close together."""
    first_seen: dict[tuple, int] = {}
    for c in cells:
        first_seen.setdefault(_input_key(c), len(first_seen))
    return sorted(cells, key=lambda c: first_seen[_input_key(c)])


def _input_key(cell: Cell) -> tuple:
    spec = workloads.get(cell.workload)
    return (cell.workload, *(cell.p[a] for a in spec.input_axes))
