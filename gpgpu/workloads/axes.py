"""Typed, named axes: parse their values, validate them, and print states as `n=2^20 local_size=256`."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Iterable

from gpgpu.errors import BadInput, GpgpuError

ROLES = ("problem", "data", "launch", "memory")


@dataclass(frozen=True)
class Axis:
    """One swept parameter.

    kind: "int" (plain integers), "pow2" (integers written and shown as 2^k), "count" (any
    integer, written either way and shown as 2^k when it is a power of two), "str" (a choice) or
    "file" (a path to an existing file, or one of `choices`, e.g. "random").
    `choices` bounds a str axis; `minimum`/`maximum` bound an int axis; `default` is used when a
    matrix does not name the axis.
    `role` says what the axis is to the readout: "problem" (what is computed: sizes, ops),
    "data" (which inputs), "launch" (occupancy-style knobs a throughput curve is drawn against)
    or "memory" (where data lives: host strategies, memory spaces, access patterns).
    """

    name: str
    kind: str
    default: tuple
    choices: tuple[str, ...] = ()
    minimum: int | None = None
    maximum: int | None = None
    help: str = ""
    role: str = "problem"

    def __post_init__(self) -> None:
        if self.role not in ROLES:
            raise ValueError(f"axis {self.name}: role {self.role!r} is not one of {ROLES}")

    def summary(self) -> dict:
        """What a stored run keeps of the axis, so its readout does not depend on today's code."""
        return {"kind": self.kind, "role": self.role, "default": list(self.default), "help": self.help}

    def parse(self, raw: object) -> int | str:
        """One value from a matrix file or `--set`; raises BadInput naming what is valid."""
        if self.kind in ("str", "file"):
            value = str(raw).strip()
            if self.kind == "file" and (value in self.choices or Path(value).is_file()):
                return value
            if value not in self.choices:
                valid = list(self.choices) + (["a path to an image file"] if self.kind == "file" else [])
                raise BadInput(f"value for axis {self.name}:", value, valid)
            return value
        value = _parse_int(self.name, raw)
        if self.kind == "pow2" and value & (value - 1):
            raise GpgpuError(f"axis {self.name} takes powers of two (2^k), got {value}")
        low = self.minimum if self.minimum is not None else -(2**63)
        high = self.maximum if self.maximum is not None else 2**63
        if not low <= value <= high:
            raise GpgpuError(f"axis {self.name}={value} out of range; valid: {self.valid_text()}")
        return value

    def parse_many(self, raws: Iterable[object]) -> tuple:
        return tuple(self.parse(r) for r in raws)

    def valid_text(self) -> str:
        if self.kind in ("str", "file"):
            return ", ".join(self.choices)
        low = format_value(self, self.minimum) if self.minimum is not None else "-inf"
        high = format_value(self, self.maximum) if self.maximum is not None else "inf"
        return f"{'powers of two ' if self.kind == 'pow2' else 'integers '}{low}..{high}"


def _parse_int(name: str, raw: object) -> int:
    if isinstance(raw, bool):
        raise GpgpuError(f"axis {name} takes integers, got {raw!r}")
    if isinstance(raw, int):
        return raw
    text = str(raw).strip().replace("**", "^")
    try:
        if "^" in text:
            base, exp = text.split("^", 1)
            return int(base) ** int(exp)
        return int(text)
    except ValueError:
        raise GpgpuError(f"axis {name} takes integers or 2^k, got {raw!r}") from None


def format_value(axis: Axis | None, value: object) -> str:
    return format_kind(axis.kind if axis is not None else None, value)


def format_kind(kind: str | None, value: object) -> str:
    """`2^20` for pow2 axes and for count axes at a power of two, the value itself otherwise."""
    if isinstance(value, int) and value > 0 and (kind == "pow2" or (kind == "count" and not value & (value - 1))):
        return f"2^{value.bit_length() - 1}"
    return str(value)


def format_state(axes: dict[str, Axis], params: dict[str, object]) -> str:
    """`n=2^20 local_size=256`, in the order the axes were declared."""
    return " ".join(f"{k}={format_value(axes.get(k), v)}" for k, v in params.items())


def parse_set_option(text: str) -> tuple[str, list[str]]:
    """`--set axis=v1,v2` -> ("axis", ["v1", "v2"])."""
    if "=" not in text:
        raise GpgpuError(f"--set takes axis=v1,v2, got {text!r}")
    name, values = text.split("=", 1)
    items = [v.strip() for v in values.split(",") if v.strip()]
    if not name.strip() or not items:
        raise GpgpuError(f"--set takes axis=v1,v2, got {text!r}")
    return name.strip(), items
