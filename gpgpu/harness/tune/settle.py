"""Settling a tune's tie set: the fastest point and its nearest contenders timed in turns.

The first look (commands/tune.tie_set) judges each point's samples against the fastest's, each
measured once during the search, seconds or minutes apart on a shared machine. Its noise floor is
three times the larger of the two points' noise, so one disturbed cell blinds it: on PoCL here the
blur study's fastest point read 15 % noise, its floor 45 %, and 18 points up to 2.3x slower came
out "ties". Settling measures the nearest contenders again against the fastest in turns (A B B A
..., as `gpgpu compare --confirm`'s paired rounds do), in a few separate
processes (rounds): whatever state a process is in, both points of a turn share it, so each round
gives each contender one ratio to the fastest that the machine's moods cancel out of.

The first look's ties are settled nearest first (by median), BATCH at a time, until a whole batch
is slower or none is left (commands/tune.settle_ties); ties further than a batch that all came out
slower are left out unsettled, and said so. A contender is slower when its median round is beyond
the threshold and every round says so (all but one from 5 rounds on, compare --confirm's rule);
otherwise it is a tie. Where a contender beats the first look's fastest in the turns, it becomes
the fastest and the others are judged against it through the same rounds.

Run as `python -m gpgpu.harness.tune.settle SPEC.json OUT.json` (`measure` does it). SPEC has the
cells (as stored; the first is the fastest), the seed, the turns and the kernels folder; OUT maps
each contender's key to its per-turn ratios to the fastest, or to {"error": "..."}.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

from gpgpu import plugins, workloads
from gpgpu.backends import kernelsrc
from gpgpu.harness.measure import TURN_MEASURE, MeasureConfig, fastest_in_turns, run_and_check
from gpgpu.harness.worker import InputCache, open_device
from gpgpu.workloads.spec import Cell

DEFAULT_ROUNDS = 3
BATCH = 8  # contenders settled at a time, nearest first, until a whole batch is slower
TURNS = 12  # turns a side per contender and round: A B B A ...
ROUND_TIMEOUT_S = 900
PACKAGE_ROOT = Path(__file__).resolve().parents[3]


@dataclass(frozen=True)
class Settled:
    """A point's verdict against the settled fastest: "fastest", "same", "slower" or "unknown"."""

    key: str
    verdict: str
    ratio: float | None  # median round ratio to the settled fastest
    reason: str


def measure(cells: list[dict[str, Any]], seed: int, rounds: int = DEFAULT_ROUNDS, turns: int = TURNS,
            kernel_dir: str | None = None, say: Callable[[str], None] = lambda _: None) -> dict[str, list]:
    """{contender key: its rounds} for `cells` (the first look's fastest first, then contenders),
    from `rounds` processes that each time every contender against the fastest in turns; judge()
    takes the union of several calls' answers."""
    contenders = cells[1:]
    found: dict[str, list] = {c["key"]: [] for c in contenders}
    with tempfile.TemporaryDirectory(prefix="gpgpu-settle-") as scratch:
        for i in range(rounds):
            say(f"settling the tie set, round {i + 1}/{rounds}: {len(contenders)} points against the fastest in turns")
            for key, turn_ratios in run_round(cells, seed, turns, kernel_dir, Path(scratch) / f"r{i}").items():
                found[key].append(turn_ratios)
    return found


def run_round(cells: list[dict[str, Any]], seed: int, turns: int, kernel_dir: str | None,
              scratch: Path) -> dict[str, Any]:
    """One process of this module: {contender key: per-turn ratios, or {"error": ...}}."""
    scratch.mkdir(parents=True, exist_ok=True)
    spec, out = scratch / "settle.json", scratch / "settle-out.json"
    stored = [{k: c[k] for k in ("key", "workload", "variant", "device", "params")} for c in cells]
    spec.write_text(json.dumps({"cells": stored, "seed": seed, "turns": turns, "kernel_dir": kernel_dir}))
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, [str(PACKAGE_ROOT), os.environ.get("PYTHONPATH")]))}
    done = subprocess.run([sys.executable, "-m", "gpgpu.harness.tune.settle", str(spec), str(out)],
                          cwd=PACKAGE_ROOT, env=env, capture_output=True, text=True, timeout=ROUND_TIMEOUT_S,
                          check=False)
    if not out.exists():
        detail = (done.stderr or done.stdout).strip()[-200:]
        return {c["key"]: {"error": f"the settling process failed: {detail}"} for c in cells[1:]}
    return json.loads(out.read_text())


def judge(anchor: str, found: dict[str, list], threshold: float) -> list[Settled]:
    """Pure: verdicts from each contender's rounds (each a list of per-turn ratios to the anchor,
    or {"error": ...}). The settled fastest is the anchor (the first look's fastest) unless the
    contender with the lowest median round calls it slower; every other point is judged by its
    rounds' ratios to the settled fastest. Fastest first, then by ratio, unknowns last."""
    per_round = {anchor: None}
    unknown: list[Settled] = []
    for key, rounds in found.items():
        errors = [r["error"] for r in rounds if isinstance(r, dict)]
        if errors or not rounds:
            unknown.append(Settled(key, "unknown", None, f"not settled: {errors[0] if errors else 'no round ran'}"))
        else:
            per_round[key] = [_median(turn_ratios) for turn_ratios in rounds]
    n_rounds = max((len(r) for r in per_round.values() if r), default=0)
    ones = [1.0] * n_rounds
    ratios = {key: (r if r is not None else ones) for key, r in per_round.items()}
    best = min(ratios, key=lambda k: (_median(ratios[k]), k != anchor))
    if best != anchor and _verdict(anchor, [1 / r for r in ratios[best]], threshold).verdict != "slower":
        best = anchor  # a contender leads only where the turns say the first look's fastest is slower
    verdicts = [Settled(best, "fastest", 1.0, _describe(ratios[best], "against the first look's fastest")
                        if best != anchor else f"{n_rounds} rounds of turns against each contender")]
    for key in ratios:
        if key != best:
            verdicts.append(_verdict(key, [r / b for r, b in zip(ratios[key], ratios[best])], threshold))
    return verdicts[:1] + sorted(verdicts[1:], key=lambda s: s.ratio) + unknown


def _verdict(key: str, ratios: list[float], threshold: float) -> Settled:
    ratio = _median(ratios)
    against = sum(1 for r in ratios if r <= 1)
    agree = against <= (1 if len(ratios) >= 5 else 0)
    slower = agree and ratio > 1 + threshold
    why = "every round beyond" if slower else ("within the threshold" if ratio <= 1 + threshold
                                               else f"{against} round(s) against")
    return Settled(key, "slower" if slower else "same", ratio,
                   f"{_describe(ratios, 'x the fastest')}: {why} ({threshold:.0%})")


def _describe(ratios: list[float], what: str) -> str:
    return f"paired rounds {'/'.join(f'{r:.3f}' for r in ratios)} {what}"


def _median(values: list[float]) -> float:
    ordered = sorted(values)
    n = len(ordered)
    return math.nan if n == 0 else (ordered[n // 2] if n % 2 else (ordered[n // 2 - 1] + ordered[n // 2]) / 2)


# ---- the settling process -----------------------------------------------------------------------
def measure_turns(cells: list[dict[str, Any]], seed: int, turns: int) -> dict[str, Any]:
    """In this process: build the fastest (cells[0]) and each contender, then time each contender
    against the fastest in turns; {contender key: [its fastest sample / the fastest's, per turn]}."""
    config = MeasureConfig.from_dict(TURN_MEASURE)
    cache = InputCache(seed)
    as_cells = [Cell(c["workload"], c["variant"], c["device"], tuple(c["params"].items())) for c in cells]
    device = open_device(as_cells[0].device)  # a tune searches one device
    try:
        built = [_build(cell, device, cache) for cell in as_cells]
        if isinstance(built[0], str):
            return {c["key"]: {"error": f"the fastest point: {built[0]}"} for c in cells[1:]}
        out: dict[str, Any] = {}
        for stored, launch in zip(cells[1:], built[1:]):
            if isinstance(launch, str):
                out[stored["key"]] = {"error": launch}
                continue
            anchor, contender = fastest_in_turns(device, built[0], launch, turns, config)
            out[stored["key"]] = [c / a for a, c in zip(anchor, contender)]
        return out
    finally:
        device.close()


def _build(cell: Cell, device, cache: InputCache):
    """The cell's verified launch, or why there is none (a point that no longer builds is its own
    answer)."""
    workload = workloads.get(cell.workload)
    inputs, reference, _ = cache.get(workload, cell)
    try:
        launch = workload.setup_for(cell.variant, cell.backend)(cell, device, inputs)
        check = run_and_check(cell, workload, device, launch, inputs, reference)
    except Exception as exc:
        return f"{type(exc).__name__}: {exc}"[:300]
    return launch if check.ok else f"does not verify: {check.detail}"[:300]


def main(argv: list[str]) -> int:
    spec_path, out_path = argv
    spec = json.loads(Path(spec_path).read_text())
    plugins.load()
    kernelsrc.set_root(spec.get("kernel_dir"))
    Path(out_path).write_text(json.dumps(measure_turns(spec["cells"], spec["seed"], spec["turns"])))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
