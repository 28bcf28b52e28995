"""Matrix files (presets in benchmarks/presets/*.toml) and their expansion into cells.

A matrix file has an optional [measure] table (budget_s, min_samples, max_samples,
noise_target, warmup, timeout_s, end_to_end_budget_s) and, per workload, a list of sweeps:

    [[reduce]]
    variants = ["tree-local", "coarsened"]   # default: every variant
    backends = ["opencl"]                     # default: every backend
    skip = "why"                              # optional: record these cells as skipped, with why
    n = ["2^12", "2^16"]                      # any axis of the workload; unnamed axes keep defaults
    access = ["strided", "contiguous"]

The matrix is the union of its sweeps; an axis applies to the variants that use it.
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from gpgpu import workloads
from gpgpu.backends import BACKENDS
from gpgpu.errors import BadInput, GpgpuError
from gpgpu.workloads.spec import Cell

_PACKAGE = Path(__file__).resolve().parent.parent


def _preset_dir() -> Path:
    """benchmarks/presets/ of the work tree, or its copy inside an installed wheel (setup.py)."""
    installed = _PACKAGE / "presets"
    return installed if installed.is_dir() else _PACKAGE.parent / "benchmarks" / "presets"


PRESET_DIR = _preset_dir()
SWEEP_KEYS = ("variants", "backends", "skip")
# [measure] keys: (number type, lowest valid value, whether the lowest itself is valid, meaning)
MEASURE_RULES = {
    "budget_s": (float, 0.0, True, "seconds of timing per cell"),
    "min_samples": (int, 1, True, "samples before the noise target may stop a cell"),
    "max_samples": (int, 1, True, "samples a cell takes at most"),
    "noise_target": (float, 0.0, False, "the median's relative error that stops a cell"),
    "warmup": (int, 0, True, "untimed launches before timing"),
    "timeout_s": (float, 0.0, False, "seconds a cell may take before its worker is replaced"),
    "end_to_end_budget_s": (float, 0.0, True, "seconds of end-to-end timing per cell"),
    "clock_warmup_s": (float, 0.0, True, "seconds of launches at most to bring a down-clocked NVIDIA GPU up"),
}
MEASURE_KEYS = tuple(MEASURE_RULES)


@dataclass
class Matrix:
    source: str
    measure: dict[str, Any] = field(default_factory=dict)
    sweeps: dict[str, list[dict[str, Any]]] = field(default_factory=dict)

    def as_dict(self) -> dict[str, Any]:
        return {"source": self.source, "measure": self.measure, "sweeps": self.sweeps}


def preset(name: str) -> Path:
    path = PRESET_DIR / f"{name}.toml"
    if not path.exists():
        names = sorted(p.stem for p in PRESET_DIR.glob("*.toml"))
        raise BadInput("preset", name, names)
    return path


def load(path: str | Path) -> Matrix:
    """A matrix file, or a preset by name (`gpu-headline` for benchmarks/presets/gpu-headline.toml)."""
    path = Path(path)
    if not path.exists() and path.suffix == "" and (PRESET_DIR / f"{path}.toml").exists():
        path = PRESET_DIR / f"{path}.toml"
    if not path.exists():
        raise GpgpuError(f"matrix file {path} does not exist; presets: "
                         + ", ".join(sorted(str(p) for p in PRESET_DIR.glob("*.toml"))))
    try:
        data = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise GpgpuError(f"matrix file {path} is not valid TOML: {exc}") from None
    matrix = Matrix(source=str(path))
    for key, value in data.items():
        if key == "measure":
            _check_keys(path, "[measure]", value, MEASURE_KEYS)
            for name, raw in value.items():
                check_measure_value(f"matrix file {path}: [measure] {name}", name, raw)
            matrix.measure = dict(value)
        elif key in workloads.names():
            sweeps = value if isinstance(value, list) else [value]
            for i, sweep in enumerate(sweeps, 1):
                where = f"[[{key}]] #{i}"
                _check_keys(path, where, sweep, SWEEP_KEYS + tuple(workloads.get(key).axes))
                _check_sweep_values(f"matrix file {path}: {where}", sweep, workloads.get(key))
            matrix.sweeps[key] = [dict(s) for s in sweeps]
        else:
            raise GpgpuError(f"matrix file {path}: unknown table [{key}]; valid: measure, "
                             + ", ".join(workloads.names()))
    return matrix


def _check_keys(path: Path, where: str, table: Any, valid: tuple[str, ...]) -> None:
    if not isinstance(table, dict):
        raise GpgpuError(f"matrix file {path}: {where} must be a table")
    for key in table:
        if key not in valid:
            raise GpgpuError(f"matrix file {path}: {where} has unknown key {key!r}; valid: {', '.join(valid)}")


def check_measure_value(where: str, name: str, raw: Any) -> float | int:
    """A [measure] value of the right type and range, or a one-line error naming what is valid
    (`--timeout` and `--budget` on the command line go through here too)."""
    kind, low, inclusive, meaning = MEASURE_RULES[name]
    valid = f"{'an integer' if kind is int else 'a number'} {'>=' if inclusive else '>'} {low:g} ({meaning})"
    if isinstance(raw, bool) or not isinstance(raw, (int, float)) or (kind is int and not isinstance(raw, int)):
        raise GpgpuError(f"{where} = {raw!r} is not valid; it takes {valid}")
    if raw != raw or raw in (float("inf"),) or (raw < low if inclusive else raw <= low):
        raise GpgpuError(f"{where} = {raw!r} is out of range; it takes {valid}")
    return raw


def _check_sweep_values(where: str, sweep: dict, spec) -> None:
    """Lists where lists belong, a string reason for `skip`, and no empty axis list."""
    for key in ("variants", "backends"):
        value = sweep.get(key, [])
        if not (isinstance(value, list) and all(isinstance(v, str) for v in value)):
            hint = f", e.g. {key} = [{value!r}]" if isinstance(value, str) else ""
            raise GpgpuError(f"{where}: {key} = {value!r} must be a list of names{hint}")
    if "skip" in sweep and not (isinstance(sweep["skip"], str) and sweep["skip"].strip()):
        raise GpgpuError(f"{where}: skip = {sweep['skip']!r} must be a non-empty string saying why")
    for axis in spec.axes:
        if axis in sweep and isinstance(sweep[axis], list) and not sweep[axis]:
            raise GpgpuError(f"{where}: axis {axis} has an empty list of values; give one or more, e.g. "
                             f"{axis} = {list(spec.axes[axis].default)!r}")


@dataclass
class Selection:
    """The CLI's filters and axis overrides."""

    workloads: list[str] = field(default_factory=list)
    variants: list[str] = field(default_factory=list)
    backends: list[str] = field(default_factory=list)
    devices: list[str] = field(default_factory=list)
    overrides: dict[str, list[str]] = field(default_factory=dict)
    fingerprints: dict[str, str] = field(default_factory=dict)  # slug -> fingerprint, for `tuned` values

    def as_dict(self) -> dict[str, Any]:
        return {"workloads": self.workloads, "variants": self.variants, "backends": self.backends,
                "devices": self.devices, "overrides": self.overrides}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> "Selection":
        return cls(**{k: list(v) if isinstance(v, list) else dict(v) for k, v in data.items()
                      if k in cls.__dataclass_fields__})

    def validate(self, matrix: Matrix, device_slugs: list[str]) -> None:
        for name in self.workloads:
            workloads.get(name)  # raises naming the valid ones
        chosen = self.workloads or list(matrix.sweeps) or list(workloads.names())
        specs = [workloads.get(w) for w in chosen]
        all_variants = sorted({v for s in specs for v in s.variants})
        for v in self.variants:
            if v not in all_variants:
                raise BadInput("variant", v, all_variants)
        for b in self.backends:
            if b not in BACKENDS:
                raise BadInput("backend", b, list(BACKENDS))
        for d in self.devices:
            if not any(matches(d, slug) for slug in device_slugs):
                raise BadInput("device", d, device_slugs)
        all_axes = sorted({a for s in specs for a in s.axes})
        for axis_name, values in self.overrides.items():
            owners = [s for s in specs if axis_name in s.axes]
            if not owners:
                raise BadInput("axis", axis_name, all_axes)
            for spec in owners:
                parse_values(spec.axes[axis_name], values)


def matches(pattern: str, slug: str) -> bool:
    """A --device filter: the slug itself, or a prefix of it up to a colon (opencl:nvidia)."""
    return slug == pattern or slug.startswith(pattern + ":")


@dataclass
class Expansion:
    """One walk of the matrix: its cells in matrix order (no duplicates) and the cells of sweeps
    that carry `skip = "reason"` (key -> reason), except those another sweep asks for."""

    cells: list[Cell]
    sweep_skips: dict[str, str]


def expand_all(matrix: Matrix, device_slugs: list[str], selection: Selection) -> Expansion:
    cells: dict[str, Cell] = {}
    skips: dict[str, str] = {}
    wanted: set[str] = set()
    for name, sweeps in matrix.sweeps.items():
        if selection.workloads and name not in selection.workloads:
            continue
        spec = workloads.get(name)
        for sweep in sweeps:
            for cell in _expand_sweep(spec, sweep, device_slugs, selection):
                cells.setdefault(cell.key(), cell)
                if "skip" in sweep:
                    skips.setdefault(cell.key(), str(sweep["skip"]))
                else:
                    wanted.add(cell.key())
    return Expansion(list(cells.values()), {k: why for k, why in skips.items() if k not in wanted})


def expand(matrix: Matrix, device_slugs: list[str], selection: Selection) -> list[Cell]:
    """Cells of the matrix for the given devices, in matrix order, without duplicates."""
    return expand_all(matrix, device_slugs, selection).cells


def _expand_sweep(spec, sweep: dict, device_slugs: list[str], selection: Selection) -> list[Cell]:
    variants = [spec.variant(v).name for v in sweep.get("variants", list(spec.variants))]
    backends = sweep.get("backends", list(BACKENDS))
    for b in backends:
        if b not in BACKENDS:
            raise BadInput("backend in matrix", b, list(BACKENDS))
    out = []
    for variant in variants:
        if selection.variants and variant not in selection.variants:
            continue
        states = _states(spec, variant, sweep, selection.overrides)
        for slug in device_slugs:
            backend = slug.split(":", 1)[0]
            if backend not in backends or (selection.backends and backend not in selection.backends):
                continue
            if selection.devices and not any(matches(d, slug) for d in selection.devices):
                continue
            if variant not in spec.backend_variants(backend):
                continue
            out.extend(Cell(spec.name, variant, slug,
                            tuple(resolve_tuned(spec, variant, slug, state, selection).items()))
                       for state in states)
    return out


def _states(spec, variant: str, sweep: dict, overrides: dict[str, list[str]]) -> list[dict]:
    import itertools

    names = spec.variant_axes(variant)
    values = []
    for axis_name in names:
        axis = spec.axes[axis_name]
        raw = overrides.get(axis_name, sweep.get(axis_name))
        if raw is None:
            values.append(axis.default)
        else:
            values.append(parse_values(axis, raw if isinstance(raw, list) else [raw]))
    return [dict(zip(names, combo)) for combo in itertools.product(*values)]


def sweep_skips(matrix: Matrix, device_slugs: list[str], selection: Selection) -> dict[str, str]:
    """Cells of sweeps that carry `skip = "reason"`: the preset names them and says why not.
    A cell that another sweep asks for (say after a --set override) is measured, not skipped."""
    return expand_all(matrix, device_slugs, selection).sweep_skips


def planned_skips(cells: list[Cell], ignored_axes: dict[str, dict[str, str]]) -> dict[str, str]:
    """Cells that differ only in an axis their device ignores: the first runs, the rest are
    skipped with the device's reason (cell key -> reason)."""
    skips: dict[str, str] = {}
    kept: set[tuple] = set()
    for cell in cells:
        ignored = ignored_axes.get(cell.device, {})
        axes = [a for a in ignored if a in cell.p]
        if not axes:
            continue
        rest = tuple((k, v) for k, v in cell.params if k not in axes)
        group = (cell.workload, cell.variant, cell.device, rest)
        if group in kept:
            skips[cell.key()] = "; ".join(ignored[a] for a in axes)
        else:
            kept.add(group)
    return skips


# ---- `AXIS=tuned`: the shape `gpgpu tune` cached for the cell's device, code and problem --------
TUNED = "tuned"
TUNABLE_ROLES = ("launch", "memory")  # the roles gpgpu tune searches


def parse_values(axis, raws) -> tuple:
    """An axis's values; `tuned` (on a launch or memory axis) stays as it is until the expansion
    knows the device (resolve_tuned)."""
    if TUNED in raws and axis.role not in TUNABLE_ROLES:
        raise GpgpuError(f"axis {axis.name}={TUNED}: only launch and memory axes are tuned; {axis.name} is a "
                         f"{axis.role} axis")
    return tuple(TUNED if raw == TUNED else axis.parse(raw) for raw in raws)


def resolve_tuned(spec, variant: str, slug: str, state: dict, selection: Selection) -> dict:
    """The state with each `tuned` value replaced from the tuned cache (a one-line error naming
    what to tune when it holds nothing for this device, code and problem)."""
    if TUNED not in state.values():
        return state
    from gpgpu.harness.tune import cache  # only a run that asks for a tuned shape reads the cache

    return cache.resolve(spec, variant, slug, state, selection.fingerprints.get(slug))
