"""The points a tune searches: the variant's launch axes (their choices, or a --set list), and a
memory axis where --set gives it several values (blur's `weights`); every other axis holds one
value. Restrictions between axes are the workload's own (Workload.invalid): such points are never
sent to a device. Limits a device reports only at setup (a work-group too large) come back from
the measurement as skipped cells."""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field
from typing import Any

from gpgpu import workloads
from gpgpu.errors import BadInput, GpgpuError
from gpgpu.workloads.axes import format_state
from gpgpu.workloads.spec import Cell

SEARCHED_ROLES = ("launch", "memory")  # a memory axis is searched only when --set lists values


@dataclass(frozen=True)
class SearchSpace:
    workload: str
    variant: str
    device: str
    axes: dict[str, tuple]  # searched axis -> its values, in the order given
    fixed: dict[str, Any]  # every other axis of the variant -> its one value
    defaulted: tuple[str, ...] = field(default=())  # int launch axes held at their default

    def points(self) -> list[dict[str, Any]]:
        names = list(self.axes)
        return [dict(zip(names, combo)) for combo in itertools.product(*self.axes.values())]

    def size(self) -> int:
        return len(self.points())

    def cell(self, point: dict[str, Any]) -> Cell:
        """The cell of a point, its params in the variant's axis order (its key is the run's)."""
        spec = workloads.get(self.workload)
        state = {**self.fixed, **point}
        params = tuple((name, state[name]) for name in spec.variant_axes(self.variant))
        return Cell(self.workload, self.variant, self.device, params)

    def invalid(self, point: dict[str, Any]) -> str | None:
        """Why the point cannot exist on any device (Workload.invalid), or None."""
        return workloads.get(self.workload).invalid(self.cell(point))

    def label(self, point: dict[str, Any]) -> str:
        return format_state(workloads.get(self.workload).axes, point)

    def as_dict(self) -> dict[str, Any]:
        return {"workload": self.workload, "variant": self.variant, "device": self.device,
                "axes": {k: list(v) for k, v in self.axes.items()}, "fixed": dict(self.fixed),
                "defaulted": list(self.defaulted)}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> "SearchSpace":
        return cls(data["workload"], data["variant"], data["device"],
                   {k: tuple(v) for k, v in data["axes"].items()}, dict(data["fixed"]),
                   tuple(data.get("defaulted", ())))


def point_key(point: dict[str, Any]) -> tuple:
    return tuple(sorted(point.items()))


def build_space(workload: str, variant: str, device: str, overrides: dict[str, list[str]]) -> SearchSpace:
    """The space of `gpgpu tune WORKLOAD --variant V --set AXIS=v1,v2 ...` on one device."""
    spec = workloads.get(workload)
    spec.variant(variant)  # raises naming the valid ones
    names = spec.variant_axes(variant)
    for name in overrides:
        if name not in names:
            raise BadInput(f"axis of {workload}/{variant}", name, list(names))
    axes: dict[str, tuple] = {}
    fixed: dict[str, Any] = {}
    defaulted = []
    for name in names:
        axis = spec.axes[name]
        given = axis.parse_many(overrides[name]) if name in overrides else None
        values = given or _default_values(axis)
        if given is None and axis.role == "launch" and axis.kind != "str" and len(values) == 1:
            defaulted.append(name)
        if len(values) > 1 and axis.role not in SEARCHED_ROLES:
            raise GpgpuError(f"tune searches launch and memory axes; {axis.role} axis {name} takes one value "
                             f"(got {', '.join(map(str, values))}): tune each problem apart")
        if len(values) > 1:
            axes[name] = tuple(dict.fromkeys(values))  # a value given twice is one point
        else:
            fixed[name] = values[0]
    if not axes:
        raise GpgpuError(f"nothing to search for {workload}/{variant}: its launch axes hold one value each; "
                         f"give several with --set, e.g. --set {_hint(spec, names)}")
    return SearchSpace(workload, variant, device, axes, fixed, tuple(defaulted))


def _default_values(axis) -> tuple:
    """A launch axis with choices searches them all; any other axis keeps its defaults."""
    if axis.role == "launch" and axis.kind == "str" and axis.choices:
        return tuple(axis.choices)
    return tuple(axis.default[:1])


def _hint(spec, names) -> str:
    launch = [n for n in names if spec.axes[n].role == "launch"] or list(names)
    return f"{launch[0]}=a,b,c"
