"""`gpgpu tune WORKLOAD --variant V [--device D] [--budget N|60s] [--strategy S] [--set AXIS=v1,v2]`:
a search over the variant's launch axes (harness/tune: optuna's samplers), every evaluated point a
cell of a run in the database. The answer is not one winner but the tie set: the fastest point and
every point `gpgpu compare`'s test cannot tell from it (readout/compare.decide on the two sample
sets, with the noise floor compare uses), then settled: the nearest of those ties timed again
against the fastest in turns, in a few processes (harness/tune/settle.py). The result is cached
per device fingerprint, code hash and problem, so `gpgpu run --set AXIS=tuned` launches the tuned shape."""

from __future__ import annotations

import argparse
import math
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, TextIO

from gpgpu.backends import KERNEL_BACKENDS
from gpgpu.errors import GpgpuError
from gpgpu.harness import results, runner
from gpgpu.harness.tune import cache, settle
from gpgpu.harness.tune.budget import BUDGET_FORM, Budget, parse_budget
from gpgpu.harness.tune.search import STRATEGIES, Trace, check_strategy, search
from gpgpu.harness.tune.session import MEASURE, TuneSession, TuneSettings, find_device
from gpgpu.harness.tune.space import build_space
from gpgpu.readout import compare
from gpgpu.readout.tables import render
from gpgpu.workloads.axes import format_state, parse_set_option

DEFAULT_SEED = 1234
DEFAULT_SHARE = 0.25  # without --budget: a quarter of the space's points
RESUME_CONFLICTS = (("workload", "WORKLOAD"), ("variant", "--variant"), ("device", "--device"), ("set", "--set"),
                    ("strategy", "--strategy"), ("seed", "--seed"), ("cell_budget", "--cell-budget"))


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("workload", nargs="?", default=None, help="the workload to tune (not with --resume)")
    parser.add_argument("--variant", default=None, help="the variant whose launch axes are searched")
    parser.add_argument("--device", default=None, help="device slug or prefix (default: the first kernel device)")
    parser.add_argument("--budget", default=None, metavar="N|SECONDS",
                        help=f"{BUDGET_FORM}; default a quarter of the space")
    parser.add_argument("--strategy", default=None,
                        help=f"{', '.join(STRATEGIES)} (default tpe: optuna's TPE, a work-group shape seen as "
                             "log2 width and log2 height)")
    parser.add_argument("--set", action="append", default=[], metavar="AXIS=V1,V2",
                        help="the values an axis takes (a list on a launch or memory axis is searched)")
    parser.add_argument("--seed", type=int, default=None, help=f"search and input seed (default {DEFAULT_SEED})")
    parser.add_argument("--cell-budget", type=float, default=None, metavar="SECONDS",
                        help=f"timing budget per evaluated cell (default {MEASURE['budget_s']})")
    parser.add_argument("--timeout", type=float, default=60.0, help="per-cell timeout in seconds")
    parser.add_argument("--threshold", type=float, default=compare.DEFAULT_THRESHOLD,
                        help="the smallest relative difference the tie test counts (compare's threshold)")
    parser.add_argument("--settle", type=int, default=settle.DEFAULT_ROUNDS, metavar="ROUNDS",
                        help="processes that time the nearest ties against the fastest in turns "
                             f"(default {settle.DEFAULT_ROUNDS}; 0: the first look's tie set as it is)")
    parser.add_argument("--resume", nargs="?", const="latest", default=None, metavar="RUN",
                        help="continue an interrupted tune (its stored settings; --budget may extend it)")
    parser.add_argument("--db", default=None, help=f"results database (default {results.DEFAULT_DB})")
    parser.add_argument("--kernel-dir", default=None, help=argparse.SUPPRESS)


@dataclass(frozen=True)
class Tie:
    cell: dict[str, Any]
    ratio: float  # median / the fastest's median
    verdict: str  # "fastest", or compare's verdict against the fastest (same, unknown)
    reason: str


def tie_set(cells: list[dict[str, Any]], threshold: float = compare.DEFAULT_THRESHOLD) -> list[Tie]:
    """The fastest verified cell and every cell compare's test does not call slower than it,
    fastest first. Each side's noise is as compare_runs takes it: the larger of the cell's stored
    noise and its device's median noise in the run; no drift term, both sides being one run."""
    verified = [c for c in cells if c["status"] == "verified" and c.get("median_s") and c.get("samples")]
    if not verified:
        return []
    fastest = min(verified, key=lambda c: c["median_s"])
    device_noise = compare.device_noise({"cells": verified})

    def noise(c: dict) -> float:
        return max(c.get("rel_noise") or 0.0, device_noise.get(c["device"], 0.0))

    ties = [Tie(fastest, 1.0, "fastest", "")]
    for c in sorted(verified, key=lambda c: c["median_s"]):
        if c is fastest:
            continue
        decision = compare.decide(fastest["samples"], c["samples"], noise(fastest), noise(c), threshold)
        if decision.verdict != "slower":
            ties.append(Tie(c, c["median_s"] / fastest["median_s"], decision.verdict, decision.reason))
    return ties


def settle_ties(ties: list[Tie], threshold: float, seed: int, rounds: int,
                kernel_dir: str | None) -> tuple[list[Tie], str]:
    """The first look's ties timed again against its fastest in turns (harness/tune/settle.py),
    nearest first, settle.BATCH at a time, until a whole batch is slower: the tie set without the
    points the turns call slower, fastest first, and a line saying what was settled."""
    anchor, pending = ties[0], ties[1:]
    found: dict[str, list] = {}
    started = time.perf_counter()
    while pending:
        batch, pending = pending[:settle.BATCH], pending[settle.BATCH:]
        found.update(settle.measure([anchor.cell] + [t.cell for t in batch], seed, rounds, kernel_dir=kernel_dir,
                                    say=lambda line: print(line, file=sys.stderr)))
        verdicts = {v.key: v.verdict for v in settle.judge(anchor.cell["key"], found, threshold)}
        if all(verdicts[t.cell["key"]] == "slower" for t in batch):
            break
    verdicts = settle.judge(anchor.cell["key"], found, threshold)
    cells = {t.cell["key"]: t.cell for t in ties}
    kept = [Tie(cells[v.key], v.ratio if v.ratio is not None else math.nan, v.verdict, v.reason)
            for v in verdicts if v.verdict != "slower"]
    slower = [v for v in verdicts if v.verdict == "slower"]
    line = (f"settled in {time.perf_counter() - started:.0f} s: {len(found)} of the first look's {len(ties) - 1} "
            f"ties timed against its fastest in turns, {rounds} processes each; {len(slower)} of them slower"
            + (f" (x{', x'.join(f'{v.ratio:.2f}' for v in slower)})" if slower else ""))
    if pending:
        line += f"; {len(pending)} further ones left out unsettled (a whole batch of nearer ones was slower)"
    if verdicts[0].key != anchor.cell["key"]:
        line += "; the first look's fastest was not the fastest in turns"
    return kept, line


def main(args, argv: list[str], out: TextIO, on_progress: Callable[[runner.Progress], None] | None = None) -> int:
    db = args.db or str(results.DEFAULT_DB)
    if args.settle < 0:
        raise GpgpuError(f"--settle {args.settle}: the rounds of paired turns, 0 (the first look only) or more")
    settings, resume_id, device = _settings(args, db)
    done = {"n": 0}

    def on_cell(cell, record):
        done["n"] += 1
        if on_progress:
            on_progress(runner.Progress(done["n"], settings.budget.evaluations or settings.space.size(), cell, record))

    session = TuneSession(db, settings, device, argv, resume_id, args.kernel_dir, on_cell)
    if resume_id is not None:
        session.matrix["tune"]["budget"] = settings.budget.as_dict()  # a resume may extend the budget
        session.results.update_matrix(resume_id, session.matrix)
    status = "interrupted"
    try:
        trace = search(settings.space, settings.strategy, settings.budget, settings.seed, session.evaluate)
        status = "complete"
    finally:
        session.finish(status)
    run = results.load(results.RunRef(results.Path(db), session.run_id))
    ties = tie_set(run["cells"], args.threshold)
    settled = ""
    if args.settle > 0 and len(ties) > 1:
        ties, settled = settle_ties(ties, args.threshold, settings.seed, args.settle, args.kernel_dir)
    out.write(report(run, settings, trace, ties, session.measured, settled) + "\n")
    if ties:
        path = _store(run, settings, device, ties)
        out.write(f"\ncached for {device['slug']} (fingerprint {device['fingerprint']}) in {path}:\n"
                  f"  gpgpu run ... --variant {settings.space.variant} "
                  + " ".join(f"--set {name}={cache.TUNED}" for name in settings.space.axes) + "\n")
    return 0 if ties else 1


def _settings(args, db: str) -> tuple[TuneSettings, int | None, dict[str, Any]]:
    if args.resume:
        given = [flag for name, flag in RESUME_CONFLICTS if getattr(args, name)]
        if given:
            raise GpgpuError(f"--resume replays the tune's stored settings; {', '.join(given)} would contradict "
                             "them (only --budget may change, to extend it)")
        run = results.load(results.parse_run_ref(args.resume, db))
        settings = TuneSettings.from_run(run)
        if args.budget is not None:
            settings.budget = parse_budget(args.budget)
        return settings, int(run["id"]), find_device(settings.space.device, KERNEL_BACKENDS)
    if not args.workload or not args.variant:
        raise GpgpuError("gpgpu tune takes WORKLOAD and --variant V (or --resume [RUN])")
    strategy = check_strategy(args.strategy or "tpe")
    overrides = dict(parse_set_option(s) for s in args.set)
    device = find_device(args.device, KERNEL_BACKENDS)
    space = build_space(args.workload, args.variant, device["slug"], overrides)
    budget = parse_budget(args.budget) if args.budget is not None else \
        Budget(evaluations=max(1, math.ceil(DEFAULT_SHARE * space.size())))
    measure = dict(MEASURE)
    if args.cell_budget is not None:
        if not args.cell_budget > 0:
            raise GpgpuError(f"--cell-budget {args.cell_budget!r}: seconds of timing per cell, > 0")
        measure["budget_s"] = args.cell_budget
    seed = DEFAULT_SEED if args.seed is None else args.seed
    return TuneSettings(space, strategy, budget, seed, measure, args.timeout), None, device


def _store(run: dict[str, Any], settings: TuneSettings, device: dict[str, Any], ties: list[Tie]) -> str:
    searched = list(settings.space.axes)

    def point(c: dict) -> dict:
        return {name: c["params"][name] for name in searched}

    verified = [c for c in run["cells"] if c["status"] == "verified" and c.get("median_s")]
    return cache.store(device["fingerprint"], device["slug"], settings.space, point(ties[0].cell),
                       [{"point": point(t.cell), "median_s": t.cell["median_s"], "verdict": t.verdict, "ratio": t.ratio}
                        for t in ties],
                       [{"point": point(c), "median_s": c["median_s"]} for c in verified],
                       f"{run['database']}#{run['id']}")


def _ms(seconds: float | None) -> str:
    return "-" if seconds is None else f"{seconds * 1e3:.4g}"


def report(run: dict[str, Any], settings: TuneSettings, trace: Trace, ties: list[Tie], measured: int,
           settled: str = "") -> str:
    space = settings.space
    spec_axes = _axes(run, space.workload)
    counts: dict[str, int] = {}
    for s in trace.steps:
        counts[s.outcome.status] = counts.get(s.outcome.status, 0) + 1
    lines = [f"tune {space.workload}/{space.variant} on {space.device} at {format_state(spec_axes, space.fixed)}",
             f"space: {space.size()} points over {', '.join(space.axes)}"
             + (f" ({len(trace.invalid)} invalid, never evaluated)" if trace.invalid else "")
             + (f"; held at their default: {', '.join(space.defaulted)} (--set them to search)"
                if space.defaulted else ""),
             f"{settings.strategy}, seed {settings.seed}: {len(trace.steps)} evaluated "
             f"({', '.join(f'{n} {k}' for k, n in sorted(counts.items()))}; {measured} measured now, "
             f"{len(trace.steps) - measured} from the stored run), {trace.stopped}; "
             f"run {run['id']} of {run['database']}",
             ""]
    if not ties:
        return "\n".join(lines + ["no point verified: no tie set"])
    body = [[i + 1, format_state(spec_axes, {k: t.cell["params"][k] for k in space.axes}), _ms(t.cell["median_s"]),
             f"{t.ratio:.3f}", f"{(t.cell.get('rel_noise') or 0):.1%}", t.verdict, t.reason[:90]]
            for i, t in enumerate(ties)]
    lines.append(f"tie set: {len(ties)} of {counts.get('verified', 0)} verified points that gpgpu compare's test "
                 "cannot tell from the fastest" + (", settled by paired turns" if settled else ""))
    if settled:
        lines.append(settled)
    lines.append(render(["#", "point", "median ms", "x fastest", "noise", "verdict", "why"], body))
    return "\n".join(lines)


def _axes(run: dict[str, Any], workload: str):
    from gpgpu import workloads

    return workloads.get(workload).axes


def run_cli(argv: list[str]) -> int:
    """`python -m gpgpu.commands.tune ...`: the subcommand on its own (one-line errors, exit 2),
    for scripts and tests until `gpgpu tune` is wired into gpgpu/cli.py."""
    from gpgpu import plugins

    parser = argparse.ArgumentParser(prog="gpgpu tune", description=__doc__.splitlines()[0])
    add_arguments(parser)
    args = parser.parse_args(argv)
    try:
        plugins.load()
        return main(args, ["tune", *argv], sys.stdout)
    except GpgpuError as exc:
        print(f"gpgpu: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"gpgpu: interrupted; evaluated cells are kept in {args.db or results.DEFAULT_DB} "
              "(continue with --resume)", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(run_cli(sys.argv[1:]))
