"""Whether each device's timer can be trusted, from what the run stored: every timed cell keeps
the median of its device-timer samples beside the median wall clock around the same launches.

- On the device's longest cell (at least LONG_S), a right device timer reads at most the wall
  clock and not much less: between AGREE_LOW and AGREE_HIGH of it. Outside that band the timer
  is untrusted for the device in this run (llvmpipe's GL_TIME_ELAPSED reads ~0 for compute: the
  GL backend falls back to wall clock for such devices, and this check would catch one it missed).
- On any cell, a device time above the wall clock is impossible: flagged.
- A cell whose end-to-end time (upload + kernel + download) came out below its kernel time says so
  (measure.end_to_end_below_kernel): at that size the kernel timer's own overhead dominates.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

LONG_S = 0.01
AGREE_LOW, AGREE_HIGH = 0.8, 1.02


@dataclass
class TimerVerdict:
    device: str
    timer: str
    trusted: bool | None  # None: no cell long enough to check
    detail: str
    impossible: int = 0  # cells whose device time exceeds the wall clock
    below_kernel: int = 0  # cells whose end-to-end time is below their kernel time


def verdicts(run: dict[str, Any]) -> list[TimerVerdict]:
    out = []
    for slug, info in sorted(run["devices"].items()):
        cells = [c for c in run["cells"] if c["device"] == slug and c["status"] == "verified"]
        checks = [(c, (c.get("detail") or {}).get("timer_check")) for c in cells]
        checks = [(c, t) for c, t in checks if t and t.get("wall_s")]
        impossible = sum(1 for _, t in checks if t["device_s"] > t["wall_s"] * AGREE_HIGH)
        below = sum(1 for c in cells if ((c.get("detail") or {}).get("end_to_end") or {}).get("below_kernel"))
        long = [(c, t) for c, t in checks if t["device_s"] >= LONG_S]
        if not long:
            verdict = TimerVerdict(slug, info.get("timer", ""), None,
                                   f"not checked: no cell ran {LONG_S * 1e3:g} ms or longer", impossible, below)
        else:
            cell, t = max(long, key=lambda ct: ct[1]["device_s"])
            ratio = t["device_s"] / t["wall_s"]
            ok = AGREE_LOW <= ratio <= AGREE_HIGH
            verdict = TimerVerdict(slug, info.get("timer", ""), ok and not impossible,
                                   f"{cell['workload']}/{cell['variant']}: device {t['device_s'] * 1e3:.4g} ms, wall "
                                   f"{t['wall_s'] * 1e3:.4g} ms (ratio {ratio:.3f})", impossible, below)
        out.append(verdict)
    return out


def untrusted(run: dict[str, Any]) -> set[str]:
    return {v.device for v in verdicts(run) if v.trusted is False}
