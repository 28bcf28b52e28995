"""Settle a recorded landscape: every point of an exhaustive sweep timed against its fastest in turns.

    python benchmarks/tuning/settle_landscape.py [--db benchmarks/tuning/results/landscapes.sqlite]
        [--runs blur=2,reduce=1] [--rounds 3] [--out benchmarks/tuning/results/settled.json]

An exhaustive sweep measures each point once, one after another, on a shared machine: a point
measured while another job held a core reads 1.2-2x slow, one measured in a quiet second reads
fast, and "within 5 % of the optimum" then counts noise (the blur recording of 2026-12-25 has one
point within 5 % and the next 1.25x slower). Here every verified point of the sweep is timed again
against the sweep's fastest point in turns (A B B A ..., harness/tune/settle.py, the same turns
`gpgpu tune` settles its tie set with), in --rounds separate processes, and its median round ratio
to the settled fastest is stored. compare_kernel_tuner.py then judges "reached within 5 %" by these
ratios, while both tools still search the recorded medians: a search sees what it would have
measured, and is scored on what the points are.

Needs the device the landscape was recorded on (its slug); the code measured is this checkout's.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(Path(__file__).resolve().parent))

import compare_kernel_tuner as ckt  # noqa: E402 - after the sys.path line
import replay_configurations  # noqa: E402 - after the sys.path line
from gpgpu import plugins  # noqa: E402 - after the sys.path line
from gpgpu.harness.tune import settle  # noqa: E402 - after the sys.path line

DEFAULT_OUT = ROOT / "benchmarks" / "tuning" / "results" / "settled.json"


def settle_landscape(land: ckt.Landscape, rounds: int) -> dict:
    """{"run", "rounds", "seconds", "points": [{"point", "ratio", "verdict", "reason"}]}, fastest first."""
    cells = sorted(land.points.values(), key=lambda c: c["median_s"])
    started = time.perf_counter()
    found = settle.measure(cells, int(land.run["seed"]), rounds, say=lambda line: print(line, file=sys.stderr))
    verdicts = settle.judge(cells[0]["key"], found, 0.05)
    names = list(land.space.axes)
    by_key = {c["key"]: c for c in cells}
    points = [{"point": {n: by_key[v.key]["params"][n] for n in names}, "ratio": v.ratio, "verdict": v.verdict,
               "median_s": by_key[v.key]["median_s"], "reason": v.reason} for v in verdicts]
    return {"run": land.run["id"], "device": land.space.device, "rounds": rounds,
            "seconds": round(time.perf_counter() - started, 1), "points": points}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--db", default=str(ckt.DEFAULT_DB))
    parser.add_argument("--runs", default="", help="study=run,... (default: each study's latest exhaustive run)")
    parser.add_argument("--rounds", type=int, default=settle.DEFAULT_ROUNDS)
    parser.add_argument("--out", default=str(DEFAULT_OUT))
    args = parser.parse_args(argv)
    plugins.load()
    runs = dict(item.split("=") for item in args.runs.split(",") if item)
    out_path = Path(args.out)
    settled = json.loads(out_path.read_text()) if out_path.exists() else {}
    for study in ckt.STUDIES:
        land = replay_configurations.load(Path(args.db), study,
                                          int(runs[study.workload]) if study.workload in runs else None)
        entry = settle_landscape(land, args.rounds)
        settled[f"{study.workload}/{study.variant}"] = entry
        near = sum(p["ratio"] is not None and p["ratio"] <= 1.05 for p in entry["points"])
        print(f"{study.workload}/{study.variant} run {land.run['id']}: {near} of {len(entry['points'])} points "
              f"within 5 % of the settled fastest ({entry['seconds']:.0f} s)")
        out_path.write_text(json.dumps(settled, indent=1))  # each study kept as soon as it is settled
    return 0


if __name__ == "__main__":
    sys.exit(main())
