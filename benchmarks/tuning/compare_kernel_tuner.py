"""Search efficiency of `gpgpu tune`'s strategies beside Kernel Tuner's, on recorded landscapes.

    python benchmarks/tuning/compare_kernel_tuner.py [--db benchmarks/tuning/results/landscapes.sqlite]
        [--out benchmarks/tuning/results/comparison] [--repeats 10] [--tolerance 0.05]

Each study's landscape is one exhaustive `gpgpu tune` run (every point measured once, on PoCL
here; see README.md for the commands). Both tools then search that landscape again, never the
device: ours through the same harness/tune/search.py loop with an evaluator that answers from the
stored cells, Kernel Tuner through its simulation mode (`simulation_mode=True` with a cachefile
written from the same cells). So both see the same times, and timing noise cannot favour one of
them: this measures search efficiency on a recorded landscape, not tuning on a live device.

Per strategy and seed: the evaluations until the first point within --tolerance of the
exhaustive optimum, and the seconds that cost. "Within" is judged by the landscape's settled
ratios (settle_landscape.py: every point timed against the fastest in turns, in separate
processes) where results/settled.json settled that run, else (or with --truth medians) by the
recorded medians, which on a shared machine count noise; the searches see the recorded medians
either way. Seconds are counted alike for both tools as the stored wall
time of every point evaluated until then (setup, build, verification, timing) plus the tool's own
time (optuna's ask/tell, measured; Kernel Tuner's whole call, shared out evenly over its
evaluations). The table gives the median over --repeats seeds; a seed that never got there within
the space's size counts as the space's size (and the `reached` column says how many did).
Writes OUT.md (the tables) and OUT.json (every repeat)."""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from gpgpu.commands.tune import tie_set  # noqa: E402 - after the sys.path line
from gpgpu.harness import results  # noqa: E402 - after the sys.path line
from gpgpu.harness.tune.budget import Budget  # noqa: E402 - after the sys.path line
from gpgpu.harness.tune.search import Outcome, Recipe, search  # noqa: E402 - after the sys.path line
from gpgpu.harness.tune.session import TuneSettings  # noqa: E402 - after the sys.path line
from gpgpu.harness.tune.space import SearchSpace, point_key  # noqa: E402 - after the sys.path line
from gpgpu.workloads.axes import format_state  # noqa: E402 - after the sys.path line
from gpgpu.workloads.common import parse_group  # noqa: E402 - after the sys.path line

DEFAULT_DB = ROOT / "benchmarks" / "tuning" / "results" / "landscapes.sqlite"
DEFAULT_OUT = ROOT / "benchmarks" / "tuning" / "results" / "comparison"
# (label, strategy): gpgpu tune's strategies, and TPE as it was before issue 19 (a shape axis such
# as blur's group a categorical) to show what the ordinal coding of shapes changed
OUR_STRATEGIES = (("random", "random"),
                  ("tpe before issue 19 (group categorical, gamma optuna's)", Recipe("tpe")),
                  ("tpe", "tpe"))
KT_STRATEGIES = ("random_sample", "genetic_algorithm", "simulated_annealing", "greedy_ils", "pso", "bayes_opt")


@dataclass(frozen=True)
class Study:
    """One landscape and how Kernel Tuner names its points: the kernel's -D defines."""

    workload: str
    variant: str
    kernel_file: str  # kernels/<...>: the file gpgpu builds, which Kernel Tuner would compile
    kernel_name: str
    block_size_names: tuple[str, ...]

    def defines(self, point: dict[str, Any]) -> dict[str, Any]:
        """The -D values gpgpu's OpenCL setup passes for this point's launch axes."""
        if self.workload == "blur":
            gx, gy = parse_group(point["group"])
            modes = {"constant": 0, "global": 1, "compile-time": 2}
            return {"GROUP_X": gx, "GROUP_Y": gy, "WEIGHTS_MODE": modes[point["weights"]],
                    "ITEMS": point["items_per_thread"]}
        return {"LOCAL_SIZE": point["local_size"], "ITEMS_PER_THREAD": point["items_per_thread"],
                "VECTOR_WIDTH": point["vector_width"]}


STUDIES = (Study("blur", "separable-local", "kernels/blur/blur.cl", "blur_rows_local", ("GROUP_X", "GROUP_Y")),
           Study("reduce", "private", "kernels/reduce/reduce.cl", "reduce_private", ("LOCAL_SIZE",)))


@dataclass
class Landscape:
    study: Study
    run: dict[str, Any]
    space: SearchSpace
    points: dict[tuple, dict[str, Any]]  # point key -> its verified cell
    sweep_s: float  # the exhaustive run's wall time over every point, skipped ones included
    settled: dict[tuple, float] | None = None  # point key -> its ratio to the fastest in turns
    settled_points: list[dict[str, Any]] | None = None  # settle_landscape.py's points, fastest first

    def optimum(self) -> dict[str, Any]:
        return min(self.points.values(), key=lambda c: c["median_s"])

    def reached(self, key: tuple, tolerance: float) -> bool:
        """Whether the point is within `tolerance` of the optimum: by its settled ratio where the
        landscape is settled (settle_landscape.py), else by its recorded median."""
        if self.settled is not None:
            ratio = self.settled.get(key)
            return ratio is not None and ratio <= 1 + tolerance
        return self.points[key]["median_s"] <= self.optimum()["median_s"] * (1 + tolerance)

    def near(self, tolerance: float) -> int:
        return sum(self.reached(key, tolerance) for key in self.points)


@dataclass(frozen=True)
class LandscapeSpace(SearchSpace):
    """The tune's space with only the points the exhaustive sweep verified: both tools search the
    same set (a point skipped there, say items_per_thread=2 in separable-local, is left out)."""

    verified: frozenset = frozenset()

    def invalid(self, point):
        return None if point_key(point) in self.verified else "not verified in the exhaustive sweep"


def load_settled(path: Path, land: Landscape) -> Landscape:
    """The landscape with its settled ratios (settle_landscape.py's file) where that file settled
    this very run; else as recorded."""
    try:
        entry = json.loads(path.read_text()).get(f"{land.study.workload}/{land.study.variant}")
    except (OSError, ValueError):
        return land
    if not entry or entry.get("run") != land.run["id"]:
        return land
    land.settled = {point_key(p["point"]): p["ratio"] for p in entry["points"]}
    land.settled_points = entry["points"]
    return land


def load_landscape(db: Path, study: Study) -> Landscape:
    store = results.Results(db, readonly=True)
    try:
        ids = [i for i in store.run_ids() if _is_exhaustive(store.run(i), study)]
        if not ids:
            raise SystemExit(f"{db} holds no exhaustive tune of {study.workload}/{study.variant}; see README.md")
        run = store.run(ids[-1])
    finally:
        store.close()
    settings = TuneSettings.from_run(run)
    names = list(settings.space.axes)
    points = {point_key({n: c["params"][n] for n in names}): c for c in run["cells"]
              if c["status"] == "verified" and c.get("median_s")}
    space = LandscapeSpace(**settings.space.__dict__, verified=frozenset(points))
    sweep_s = sum(float(c["detail"].get("wall_s") or 0.0) for c in run["cells"])
    return Landscape(study, run, space, points, sweep_s)


def _is_exhaustive(run: dict[str, Any], study: Study) -> bool:
    tune = run["matrix"].get("tune") or {}
    space = tune.get("space") or {}
    return (tune.get("strategy") == "exhaustive" and space.get("workload") == study.workload
            and space.get("variant") == study.variant)


def replay_ours(land: Landscape, strategy: str | Recipe, seed: int, tolerance: float) -> dict[str, Any]:
    def evaluate(point):
        cell = land.points[point_key(point)]
        return Outcome("verified", cell["median_s"], float(cell["detail"].get("wall_s") or 0.0))

    trace = search(land.space, strategy, Budget(evaluations=len(land.points)), seed, evaluate)
    hit = next((s for s in trace.steps if s.outcome.ok and land.reached(point_key(s.point), tolerance)), None)
    return {"evaluations": hit.evaluations if hit else None, "seconds": hit.elapsed_s if hit else None,
            "total_evaluations": len(trace.steps), "tool_s": trace.sampler_s}


def kernel_tuner_cache(land: Landscape, path: Path) -> tuple[dict[str, list], dict[str, dict]]:
    """A Kernel Tuner cachefile of the landscape: the kernel's defines as tune parameters, each
    point's stored samples as its times (ms), its stored wall time as compile + benchmark time."""
    study = land.study
    by_key: dict[str, dict] = {}
    values: dict[str, list] = {}
    for cell in land.points.values():
        params = study.defines(cell["params"])
        for name, value in params.items():
            values.setdefault(name, [])
            if value not in values[name]:
                values[name].append(value)
        wall_ms = 1e3 * float(cell["detail"].get("wall_s") or 0.0)
        by_key[",".join(str(v) for v in params.values())] = {
            **params, "time": 1e3 * cell["median_s"], "times": [1e3 * s for s in cell["samples"]],
            "compile_time": 0.0, "verification_time": 0.0, "benchmark_time": wall_ms,
            "framework_time": 0.0, "strategy_time": 0.0, "timestamp": cell["measured_at"]}
    tune_params = {name: sorted(v) for name, v in values.items()}
    # every key of the product must be in the cache or fail the restrictions: the restriction is
    # the landscape's own set of points
    data = {"device_name": land.space.device, "kernel_name": study.kernel_name, "problem_size": [1, 1, 1],
            "tune_params_keys": list(tune_params), "tune_params": tune_params, "objective": "time",
            "cache": by_key}
    path.write_text(json.dumps(data))
    return tune_params, by_key


def replay_kernel_tuner(land: Landscape, strategy: str, seed: int, tolerance: float, cachefile: Path,
                        tune_params: dict[str, list], by_key: dict[str, dict]) -> dict[str, Any]:
    import kernel_tuner

    names = list(tune_params)

    def allowed(p):  # Kernel Tuner passes a dict of the tune parameters
        return ",".join(str(p[n]) for n in names) in by_key

    started = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        found, _ = kernel_tuner.tune_kernel(
            land.study.kernel_name, (ROOT / land.study.kernel_file).read_text(), (1, 1, 1), [], tune_params,
            restrictions=[allowed], lang="OpenCL", block_size_names=list(land.study.block_size_names),
            strategy=strategy, strategy_options={"max_fevals": len(by_key)}, cache=str(cachefile),
            simulation_mode=True, quiet=True, seed=seed)
    tool_s = time.perf_counter() - started
    order = []
    for r in found:
        key = ",".join(str(r[n]) for n in names)
        if key in by_key and key not in order and "__error__" not in r:
            order.append(key)
    point_of = {",".join(str(v) for v in land.study.defines(c["params"]).values()): key
                for key, c in land.points.items()}
    spent = 0.0
    per_eval_tool = tool_s / max(len(order), 1)
    for i, key in enumerate(order, 1):
        spent += by_key[key]["benchmark_time"] / 1e3 + per_eval_tool
        if land.reached(point_of[key], tolerance):
            return {"evaluations": i, "seconds": spent, "total_evaluations": len(order), "tool_s": tool_s}
    return {"evaluations": None, "seconds": None, "total_evaluations": len(order), "tool_s": tool_s}


def summarise(runs: list[dict[str, Any]], land: Landscape) -> dict[str, Any]:
    size = len(land.points)
    evals = [r["evaluations"] if r["evaluations"] is not None else size for r in runs]
    secs = [r["seconds"] if r["seconds"] is not None else land.sweep_s for r in runs]
    return {"median_evaluations": statistics.median(evals), "median_seconds": statistics.median(secs),
            "share": statistics.median(evals) / size, "reached": sum(r["evaluations"] is not None for r in runs)}


def study_tables(land: Landscape, rows: list[list], ties, robust: int = 0) -> str:
    spec_axes = __import__("gpgpu.workloads", fromlist=["get"]).get(land.study.workload).axes
    best = land.optimum()
    names = list(land.space.axes)
    near = sum(c["median_s"] <= best["median_s"] * 1.05 for c in land.points.values())
    settled = (f" Settled in turns (settle_landscape.py): {land.near(0.05)} of {len(land.points)} within 5 % of "
               "the fastest; \"reached\" below is judged by these ratios, the searches seeing the recorded "
               "medians.") if land.settled is not None else ""
    head = (f"### {land.study.workload}/{land.study.variant} on {land.space.device} at "
            f"{format_state(spec_axes, land.space.fixed)}\n\n"
            f"Exhaustive sweep (run {land.run['id']}): {land.space.size()} points, {len(land.points)} verified, "
            f"{land.sweep_s:.1f} s of wall time. Optimum: "
            f"{format_state(spec_axes, {n: best['params'][n] for n in names})} at {best['median_s'] * 1e3:.4g} ms; "
            f"points within 5 % of it: {near} of {len(land.points)}.{settled}\n")
    table = _markdown(["tool", "strategy", "evaluations to 5 % (median)", "% of exhaustive", "seconds to 5 % (median)",
                       "reached", f"% of exhaustive, median over {robust} seeds" if robust else "-"], rows)
    if land.settled_points is not None:
        kept = [p for p in land.settled_points if p["verdict"] in ("fastest", "same")]
        tie_rows = [[i + 1, format_state(spec_axes, p["point"]), f"{p['median_s'] * 1e3:.4g}", f"{p['ratio']:.3f}",
                     p["verdict"], p["reason"]] for i, p in enumerate(kept)]
        ties_md = _markdown(["#", "point", "recorded median ms", "x fastest in turns", "verdict", "rounds"], tie_rows)
        ties = (f"Tie set, settled by paired turns (settle_landscape.py; {len(kept)} of {len(land.points)} points, "
                "the others slower in every round)")
        return f"{head}\n{table}\n\n{ties}:\n\n{ties_md}\n"
    tie_rows = [[i + 1, format_state(spec_axes, {n: t.cell["params"][n] for n in names}),
                 f"{t.cell['median_s'] * 1e3:.4g}", f"{t.ratio:.3f}", t.verdict] for i, t in enumerate(ties)]
    ties_md = _markdown(["#", "point", "median ms", "x fastest", "verdict"], tie_rows)
    ties = "Tie set of the exhaustive run (gpgpu compare's test against the fastest, first look)"
    return f"{head}\n{table}\n\n{ties}:\n\n{ties_md}\n"


def _markdown(header: list[str], rows: list[list]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(str(c) for c in row) + " |" for row in rows]
    return "\n".join(lines)


def run_study(land: Landscape, repeats: int, tolerance: float, workdir: Path,
              robust: int = 0) -> tuple[list[list], dict]:
    size = len(land.points)
    more = max(robust, repeats)
    rows = [["exhaustive", "every point", size, "100 %", f"{land.sweep_s:.1f}", "-", "-"]]
    every: dict[str, list] = {}
    for label, strategy in OUR_STRATEGIES:
        runs = [replay_ours(land, strategy, seed, tolerance) for seed in range(more)]
        every[f"gpgpu tune/{label}"] = runs
        wide = summarise(runs, land)
        rows.append(_row("gpgpu tune (optuna)", label, summarise(runs[:repeats], land), repeats)
                    + [f"{100 * wide['share']:.0f} % ({wide['reached']}/{more})" if robust else "-"])
    cachefile = workdir / f"{land.study.workload}.json"
    tune_params, by_key = kernel_tuner_cache(land, cachefile)
    for strategy in KT_STRATEGIES:
        try:
            runs = [replay_kernel_tuner(land, strategy, seed, tolerance, cachefile, tune_params, by_key)
                    for seed in range(repeats)]
        except Exception as exc:
            rows.append(["Kernel Tuner", strategy, "-", "-", "-", f"failed: {type(exc).__name__}: {exc}"[:80], "-"])
            continue
        every[f"kernel_tuner/{strategy}"] = runs
        rows.append(_row("Kernel Tuner (simulation)", strategy, summarise(runs, land), repeats) + ["-"])
    return rows, every


def _row(tool: str, strategy: str, s: dict, repeats: int) -> list:
    return [tool, strategy, f"{s['median_evaluations']:g}", f"{100 * s['share']:.0f} %",
            f"{s['median_seconds']:.2f}", f"{s['reached']}/{repeats}"]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--db", default=str(DEFAULT_DB))
    parser.add_argument("--out", default=str(DEFAULT_OUT), help="writes OUT.md and OUT.json")
    parser.add_argument("--repeats", type=int, default=10)
    parser.add_argument("--tolerance", type=float, default=0.05)
    parser.add_argument("--truth", choices=("settled", "medians"), default="settled",
                        help="judge 'within tolerance' by the settled ratios where --settled holds the run "
                             "(default), or by the recorded medians")
    parser.add_argument("--settled", default=str(DEFAULT_DB.parent / "settled.json"))
    parser.add_argument("--robust", type=int, default=30,
                        help="also replay gpgpu tune's strategies over this many seeds (a column of its own)")
    args = parser.parse_args(argv)
    sections, dump = [], {}
    with tempfile.TemporaryDirectory(prefix="kt-cache-") as tmp:
        for study in STUDIES:
            land = load_landscape(Path(args.db), study)
            if args.truth == "settled":
                land = load_settled(Path(args.settled), land)
            rows, every = run_study(land, args.repeats, args.tolerance, Path(tmp), args.robust)
            sections.append(study_tables(land, rows, tie_set(land.run["cells"]), args.robust))
            dump[f"{study.workload}/{study.variant}"] = {"run": land.run["id"], "points": len(land.points),
                                                         "sweep_s": land.sweep_s, "repeats": every}
    text = (f"# Search efficiency on recorded landscapes (within {args.tolerance:.0%} of the exhaustive optimum, "
            f"median over {args.repeats} seeds)\n\n"
            "Each study's latest exhaustive run in the database. configurations.md replays every search "
            "configuration tried for issue 19 on more recordings; README.md says what `tpe` is.\n\n"
            + "\n".join(sections))
    Path(args.out + ".md").write_text(text)
    Path(args.out + ".json").write_text(json.dumps(dump, indent=1, default=str))
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
