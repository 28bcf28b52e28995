"""The search configurations tried for issue 19, replayed on recorded landscapes.

    python benchmarks/tuning/replay_configurations.py [--db benchmarks/tuning/results/landscapes.sqlite]
        [--runs blur=4,reduce=3] [--seeds 30] [--out benchmarks/tuning/results/configurations]

Each configuration is a Recipe of harness/tune/search.py (an optuna sampler, its settings, how a
work-group shape looks to it), replayed through the same search loop and counted as
compare_kernel_tuner.py counts: evaluations until the first point within 5 % of the exhaustive
optimum (by the settled ratios where results/settled.json settled the run, as there), a seed
that never got there counting as the space's size. Both the median over the first
10 seeds and over --seeds are given, as a share of the landscape's points. --runs picks which
exhaustive run is each study's landscape (default: the latest, as compare_kernel_tuner.py takes).

--synthetic replaces the blur landscape's times by a bowl in log2 width x log2 height times a
factor per weight space, its optimum put at each of the 42 points in turn (2 seeds each): a search
whose proposals do not depend on the times (random, or any fixed order) has exactly a uniform
position of the optimum over the placements, median 50 %; the structure a strategy learns shows as
less. It does not favour any one shape, unlike the recordings here, where 8x8 was fastest each time."""

from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(Path(__file__).resolve().parent))

import compare_kernel_tuner as ckt  # noqa: E402 - after the sys.path line
from gpgpu.harness import results  # noqa: E402 - after the sys.path line
from gpgpu.harness.tune.budget import Budget  # noqa: E402 - after the sys.path line
from gpgpu.harness.tune.search import Outcome, Recipe, search  # noqa: E402 - after the sys.path line
from gpgpu.workloads.common import parse_group  # noqa: E402 - after the sys.path line

CONFIGURATIONS = (
    ("random", "random"),
    ("tpe before issue 19: group categorical, multivariate, 5 startup", Recipe("tpe")),
    ("  univariate", Recipe("tpe", multivariate=False)),
    ("  8 startup trials", Recipe("tpe", startup=8)),
    ("  n_ei_candidates 2", Recipe("tpe", options=(("n_ei_candidates", 2),))),
    ("  gamma 25 %", Recipe("tpe", good_share=0.25)),
    ("group as ordinals log2 w, log2 h (xy)", Recipe("tpe", "xy")),
    ("  xy, univariate", Recipe("tpe", "xy", multivariate=False)),
    ("  xy, 8 startup", Recipe("tpe", "xy", startup=8)),
    ("group as log2 work-items, log2 aspect (size-aspect)", Recipe("tpe", "size-aspect")),
    ("xy, gamma 15 %", Recipe("tpe", "xy", good_share=0.15)),
    ("xy, gamma 25 % (tpe now)", "tpe"),
    ("xy, gamma 35 %", Recipe("tpe", "xy", good_share=0.35)),
)


# the few --synthetic replays (84 searches each)
SYNTHETIC = ("random", "tpe before issue 19: group categorical, multivariate, 5 startup", "  gamma 25 %",
             "group as ordinals log2 w, log2 h (xy)", "xy, gamma 25 % (tpe now)")


def load(db: Path, study: ckt.Study, run_id: int | None) -> ckt.Landscape:
    if run_id is None:
        return ckt.load_landscape(db, study)
    store = results.Results(db, readonly=True)
    try:
        ids = [i for i in store.run_ids() if ckt._is_exhaustive(store.run(i), study)]
    finally:
        store.close()
    if run_id not in ids:
        raise SystemExit(f"run {run_id} of {db} is not an exhaustive tune of {study.workload}/{study.variant}")
    original = ckt.results.Results.run_ids
    ckt.results.Results.run_ids = lambda self: [i for i in original(self) if i <= run_id]
    try:
        return ckt.load_landscape(db, study)
    finally:
        ckt.results.Results.run_ids = original


def synthetic(land: ckt.Landscape, strategy, tolerance: float, seeds: int = 2) -> list[int]:
    """Evaluations to the optimum of the bowl, for each placement of it and seed."""
    weights = list(land.space.axes["weights"])
    points = [dict(key) for key in land.points]
    counts = []
    for best in points:
        x0, y0 = (math.log2(v) for v in parse_group(best["group"]))

        def ms(p, x0=x0, y0=y0, w0=weights.index(best["weights"])):
            x, y = (math.log2(v) for v in parse_group(p["group"]))
            return (1 + 0.2 * math.hypot(x - x0, y - y0)) * (1 + 0.25 * ((weights.index(p["weights"]) - w0) % 3))

        for seed in range(seeds):
            trace = search(land.space, strategy, Budget(evaluations=len(points)), seed,
                           lambda p, ms=ms: Outcome("verified", 1e-3 * ms(p), 0.1))
            counts.append(trace.first_within(1e-3 * ms(best), tolerance).evaluations)
    return counts


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--db", default=str(ckt.DEFAULT_DB))
    parser.add_argument("--runs", default="", help="study=run,... (default: each study's latest exhaustive run)")
    parser.add_argument("--seeds", type=int, default=30)
    parser.add_argument("--tolerance", type=float, default=0.05)
    parser.add_argument("--out", default=None, help="writes OUT.md and OUT.json")
    parser.add_argument("--truth", choices=("settled", "medians"), default="settled",
                        help="judge 'within tolerance' as compare_kernel_tuner.py does")
    parser.add_argument("--settled", default=str(ckt.DEFAULT_DB.parent / "settled.json"))
    parser.add_argument("--synthetic", action="store_true", help="the bowl on blur's points instead (see above)")
    args = parser.parse_args(argv)
    runs = dict(item.split("=") for item in args.runs.split(",") if item)
    lands = [load(Path(args.db), s, int(runs[s.workload]) if s.workload in runs else None) for s in ckt.STUDIES]
    if args.truth == "settled":
        lands = [ckt.load_settled(Path(args.settled), land) for land in lands]
    if args.synthetic:
        return synthetic_table(lands[0], args)
    head = ["configuration"] + [f"{land.study.workload} run {land.run['id']}, {n} seeds"
                                for land in lands for n in (10, args.seeds)]
    rows, dump = [], {}
    for label, strategy in CONFIGURATIONS:
        row = [label]
        for land in lands:
            found = [ckt.replay_ours(land, strategy, seed, args.tolerance)["evaluations"] for seed in range(args.seeds)]
            counts = [n if n is not None else len(land.points) for n in found]
            dump.setdefault(label, {})[f"{land.study.workload}/{land.run['id']}"] = counts
            row += [f"{100 * statistics.median(counts[:10]) / len(land.points):.0f} %",
                    f"{100 * statistics.median(counts) / len(land.points):.0f} %"]
        rows.append(row)
        print(" | ".join(row), flush=True)
    names = [f"{land.study.workload}/{land.study.variant} run {land.run['id']} on {land.space.device} "
             f"({len(land.points)} points)" for land in lands]
    text = f"Landscapes: {', '.join(names)}\n\n" + ckt._markdown(head, rows) + "\n"
    if args.out:
        Path(args.out + ".md").write_text(text)
        Path(args.out + ".json").write_text(json.dumps(dump, indent=1))
    print(text)
    return 0


def synthetic_table(land: ckt.Landscape, args) -> int:
    rows, dump = [], {}
    for label, strategy in CONFIGURATIONS:
        if label not in SYNTHETIC:
            continue
        counts = synthetic(land, strategy, args.tolerance)
        dump[label] = counts
        n = len(land.points)
        rows.append([label, f"{100 * statistics.median(counts) / n:.0f} %",
                     f"{100 * statistics.mean(counts) / n:.0f} %",
                     f"{100 * sum(c <= n / 4 for c in counts) / len(counts):.0f} %"])
        print(" | ".join(rows[-1]), flush=True)
    text = (f"Synthetic bowl on the {len(land.points)} points of blur run {land.run['id']}, optimum at each point in "
            "turn, 2 seeds each\n\n" + ckt._markdown(["configuration", "median", "mean", "placements x seeds within "
                                                       "a quarter"], rows) + "\n")
    if args.out:
        Path(args.out + ".md").write_text(text)
        Path(args.out + ".json").write_text(json.dumps(dump, indent=1))
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
