"""What `--budget` means: a number of evaluations ("30") or seconds of searching ("60s", "2m")."""

from __future__ import annotations

import re
from dataclasses import dataclass

from gpgpu.errors import GpgpuError

BUDGET_FORM = "N (evaluations, e.g. 30) or a duration (60s, 2.5m, 1h)"
_UNITS = {"s": 1.0, "m": 60.0, "h": 3600.0}


@dataclass(frozen=True)
class Budget:
    """At most `evaluations` measured points, or at most `seconds` of wall time (one of the two)."""

    evaluations: int | None = None
    seconds: float | None = None

    def spent(self, evaluations: int, elapsed_s: float) -> bool:
        if self.evaluations is not None:
            return evaluations >= self.evaluations
        return elapsed_s >= self.seconds

    def text(self) -> str:
        return f"{self.evaluations} evaluations" if self.evaluations is not None else f"{self.seconds:g} s"

    def as_dict(self) -> dict:
        return {"evaluations": self.evaluations, "seconds": self.seconds}

    @classmethod
    def from_dict(cls, data: dict) -> "Budget":
        return cls(data.get("evaluations"), data.get("seconds"))


def parse_budget(text: str) -> Budget:
    """"30" -> 30 evaluations; "60s" / "2.5m" / "1h" -> seconds. One line naming the forms otherwise."""
    raw = str(text).strip().lower()
    if re.fullmatch(r"\d+", raw):
        count = int(raw)
        if count < 1:
            raise GpgpuError(f"--budget {text!r}: at least 1 evaluation; it takes {BUDGET_FORM}")
        return Budget(evaluations=count)
    match = re.fullmatch(r"(\d+(?:\.\d*)?|\.\d+)\s*([smh])", raw)
    if not match:
        raise GpgpuError(f"--budget {text!r} is not valid; it takes {BUDGET_FORM}")
    seconds = float(match.group(1)) * _UNITS[match.group(2)]
    if seconds <= 0:
        raise GpgpuError(f"--budget {text!r}: a duration must be > 0; it takes {BUDGET_FORM}")
    return Budget(seconds=seconds)
