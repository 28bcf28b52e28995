"""The search loop: an optuna sampler proposes points of a SearchSpace, an evaluator answers them.

The sampler is optuna's (RandomSampler, TPESampler; exhaustive enqueues every point in order), so
no optimiser is written here. What this loop adds is what a benchmark needs around it:

- a point Workload.invalid rules out is told to the sampler as failed and never evaluated;
- a point already answered is not evaluated again (samplers repeat themselves in small spaces):
  the sampler is told "failed" for the repeat, so its model is not skewed by duplicates, and after
  STALL repeats in a row the next trial is an unseen point drawn from the seeded generator;
- a point the device skipped or failed (a work-group too large) counts as evaluated and is told
  as failed: TPE leaves failed trials out of its model.

Numeric axes are ordinals to the sampler (Coding), and so, under tpe, is a work-group shape axis
("8x8", "32x4": log2 width and log2 height); a proposal between the shapes the axis lists is told
failed and its nearest shape is enqueued as the next trial (not evaluated twice if already known).
The objective is log(median seconds): rank-based TPE does not care, a GP would.
Evaluations are counted as points sent to the evaluator; seconds as the evaluator's stated cost
(a measurement's wall time, or the stored wall time when replaying) plus the sampler's own time.
"""

from __future__ import annotations

import functools
import inspect
import math
import random
import time
import warnings
from dataclasses import dataclass, field
from typing import Any, Callable

from gpgpu.errors import BadInput, GpgpuError
from gpgpu.harness.tune.budget import Budget
from gpgpu.harness.tune.space import SearchSpace, point_key

STRATEGIES = ("exhaustive", "random", "tpe")
STALL = 3  # repeated proposals in a row before an unseen point is enqueued


@dataclass(frozen=True)
class Outcome:
    """What evaluating one point gave: its status (verified, failed, skipped, timeout, crashed),
    its median time where verified, and what the evaluation cost in seconds."""

    status: str
    median_s: float | None = None
    cost_s: float = 0.0
    reused: bool = False  # answered from a stored cell (a resumed tune), not measured now

    @property
    def ok(self) -> bool:
        return self.status == "verified" and self.median_s is not None and self.median_s > 0


@dataclass
class Step:
    point: dict[str, Any]
    outcome: Outcome
    evaluations: int  # evaluations done once this one was
    elapsed_s: float  # search seconds spent once this one was (costs + sampler time)


@dataclass
class Trace:
    steps: list[Step] = field(default_factory=list)
    stopped: str = ""
    invalid: dict[tuple, str] = field(default_factory=dict)  # point key -> why never evaluated
    sampler_s: float = 0.0

    def best(self) -> Step | None:
        ok = [s for s in self.steps if s.outcome.ok]
        return min(ok, key=lambda s: s.outcome.median_s) if ok else None

    def first_within(self, optimum_s: float, tolerance: float) -> Step | None:
        """The first step whose point is within `tolerance` of `optimum_s` (None: never)."""
        for s in self.steps:
            if s.outcome.ok and s.outcome.median_s <= optimum_s * (1 + tolerance):
                return s
        return None


Evaluator = Callable[[dict[str, Any]], Outcome]


def check_strategy(name: str) -> str:
    if name not in STRATEGIES:
        raise BadInput("strategy", name, list(STRATEGIES))
    return name


@dataclass(frozen=True)
class Recipe:
    """What a strategy is: which optuna sampler, with which settings, and how points look to it."""

    sampler: str  # "random" or "tpe" (exhaustive: random, every trial enqueued)
    shapes: str = "categorical"  # a "WxH" axis to the sampler: "categorical", or ordinals "xy" / "size-aspect"
    startup: int = 5  # TPE's n_startup_trials: random trials before its model is used
    multivariate: bool = True
    good_share: float | None = None  # TPE's gamma as a share of the trials (None: optuna's own, 10 %)
    options: tuple = ()  # any other TPESampler keyword arguments, as (name, value) pairs


# tpe: a shape axis as two ordinals (log2 width, log2 height), and TPE's "good" density fit to the
# best quarter of the trials rather than optuna's tenth (which is one trial below ten: the model then
# proposes the best point again and again, and the loop's fallback turns the search into a random one)
RECIPES = {"exhaustive": Recipe("random"), "random": Recipe("random"),
           "tpe": Recipe("tpe", shapes="xy", good_share=0.25)}


def recipe(strategy: str | Recipe) -> Recipe:
    return strategy if isinstance(strategy, Recipe) else RECIPES[check_strategy(strategy)]


def make_sampler(strategy: str | Recipe, seed: int):
    optuna = _optuna()
    r = recipe(strategy)
    if r.sampler != "tpe":
        return optuna.samplers.RandomSampler(seed=seed)  # exhaustive: every trial is enqueued
    # few startup trials: the spaces here are tens of points, and the budget a quarter of them
    options: dict[str, Any] = {"seed": seed, "n_startup_trials": r.startup, "multivariate": r.multivariate,
                               **dict(r.options)}
    if r.good_share is not None and "gamma" in inspect.signature(optuna.samplers.TPESampler).parameters:
        options["gamma"] = functools.partial(_good_trials, r.good_share)  # optuna 6 drops gamma: its own then
    with warnings.catch_warnings():  # multivariate TPE is "experimental", gamma "deprecated" in optuna's terms
        warnings.simplefilter("ignore")
        return optuna.samplers.TPESampler(**options)


def _good_trials(share: float, n: int) -> int:
    """TPE's gamma: how many of the n trials its "good" density is fit to."""
    return max(2, math.ceil(share * n))


def search(space: SearchSpace, strategy: str | Recipe, budget: Budget, seed: int, evaluate: Evaluator,
           on_step: Callable[[Step], None] | None = None) -> Trace:
    """Ask, evaluate, tell until the budget is spent or every valid point is known. `strategy` is
    one of STRATEGIES, or a Recipe (benchmarks/tuning replays configurations that way)."""
    optuna = _optuna()
    r = recipe(strategy)
    study = optuna.create_study(direction="minimize", sampler=make_sampler(r, seed))
    coding = Coding(space, r.shapes)
    distributions = coding.distributions(optuna)
    trace = Trace()
    valid = _valid_points(space, trace)
    if not valid:
        raise GpgpuError(f"every point of the space is invalid: {next(iter(trace.invalid.values()))}")
    if strategy == "exhaustive":
        for point in valid:
            study.enqueue_trial(coding.encode(point))
    known: dict[tuple, Outcome] = {}
    rng = random.Random(seed)
    repeats, cost_s = 0, 0.0
    while True:
        evaluations = len(trace.steps)
        if len(known) == len(valid):
            trace.stopped = f"every valid point evaluated ({len(valid)})"
            break
        if budget.spent(evaluations, cost_s + trace.sampler_s):
            trace.stopped = f"budget spent ({budget.text()})"
            break
        started = time.perf_counter()
        trial = study.ask(distributions)
        point = coding.decode(trial.params)
        key = point_key(point)
        trace.sampler_s += time.perf_counter() - started
        if not coding.exact(trial.params) and key not in trace.invalid and key not in known:
            # a proposal between shapes: told failed, and the nearest shape's own params are the next
            # trial, so the model learns each time at the coordinates of the point it was measured at
            _tell(study, trial, None, trace)
            study.enqueue_trial(coding.encode(point))
            continue
        if key in trace.invalid or key in known:
            _tell(study, trial, None, trace)
            repeats += 1
            if repeats >= STALL:
                study.enqueue_trial(coding.encode(_unseen(valid, known, rng)))
                repeats = 0
            continue
        repeats = 0
        outcome = evaluate(point)
        known[key] = outcome
        cost_s += outcome.cost_s
        _tell(study, trial, outcome, trace)
        step = Step(point, outcome, len(trace.steps) + 1, cost_s + trace.sampler_s)
        trace.steps.append(step)
        if on_step:
            on_step(step)
    return trace


class Coding:
    """How points look to the sampler: a numeric axis as the index of its value in sorted order
    (an ordinal, so TPE learns that local_size=64 lies between 32 and 128; the values are mostly
    powers of two, so the index is their log), any other axis as a categorical of its values --
    except a work-group shape axis ("8x8", "32x4", ...) under `shapes` "xy" (two ordinals: the
    rank of log2 width, of log2 height) or "size-aspect" (log2 of the work-items, log2 of
    width/height). The ordinals of a shape axis span a grid the shapes fill only in part: a
    proposal off them decodes to the nearest shape (`exact` says whether it was one)."""

    def __init__(self, space: SearchSpace, shapes: str = "categorical"):
        self.axes = space.axes
        self.ordered = {name: sorted(values) for name, values in space.axes.items()
                        if all(isinstance(v, int) and not isinstance(v, bool) for v in values)}
        self.shapes: dict[str, dict[str, tuple[int, int]]] = {}  # axis -> value -> its two ordinals
        self.levels: dict[str, tuple[list, list]] = {}  # axis -> the coordinate values each ordinal indexes
        if shapes != "categorical":
            for name, values in space.axes.items():
                coords = {v: _shape_coords(v, shapes) for v in values} if name not in self.ordered else {}
                if coords and all(c is not None for c in coords.values()):
                    a = sorted({c[0] for c in coords.values()})
                    b = sorted({c[1] for c in coords.values()})
                    self.levels[name] = (a, b)
                    self.shapes[name] = {v: (a.index(c[0]), b.index(c[1])) for v, c in coords.items()}

    def distributions(self, optuna) -> dict[str, Any]:
        out: dict[str, Any] = {}
        for name, values in self.axes.items():
            if name in self.shapes:
                a, b = self.levels[name]
                out[f"{name}.0"] = optuna.distributions.IntDistribution(0, len(a) - 1)
                out[f"{name}.1"] = optuna.distributions.IntDistribution(0, len(b) - 1)
            elif name in self.ordered:
                out[name] = optuna.distributions.IntDistribution(0, len(self.ordered[name]) - 1)
            else:
                out[name] = optuna.distributions.CategoricalDistribution(list(values))
        return out

    def encode(self, point: dict[str, Any]) -> dict[str, Any]:
        out: dict[str, Any] = {}
        for name, v in point.items():
            if name in self.shapes:
                out[f"{name}.0"], out[f"{name}.1"] = self.shapes[name][v]
            else:
                out[name] = self.ordered[name].index(v) if name in self.ordered else v
        return out

    def decode(self, params: dict[str, Any]) -> dict[str, Any]:
        out: dict[str, Any] = {}
        for name in self.axes:
            if name in self.shapes:
                out[name] = self._nearest(name, params[f"{name}.0"], params[f"{name}.1"])
            else:
                out[name] = self.ordered[name][params[name]] if name in self.ordered else params[name]
        return out

    def exact(self, params: dict[str, Any]) -> bool:
        """Whether the params are a point's own (every shape axis's ordinals those of one shape)."""
        return all((params[f"{n}.0"], params[f"{n}.1"]) in self.shapes[n].values() for n in self.shapes)

    def _nearest(self, name: str, i: int, j: int):
        """The shape whose ordinals are nearest (i, j), the first in the axis's order on a tie."""
        ranks = self.shapes[name]
        return min(self.axes[name], key=lambda v: (ranks[v][0] - i) ** 2 + (ranks[v][1] - j) ** 2)


def _shape_coords(value, how: str) -> tuple[int, int] | None:
    """A "WxH" value's log2 width and height ("xy") or log2 work-items and log2 aspect
    ("size-aspect"); None for any other value (W and H must be powers of two)."""
    if not isinstance(value, str):
        return None
    parts = value.split("x")
    if len(parts) != 2 or not all(p.isdigit() and int(p) > 0 and int(p) & (int(p) - 1) == 0 for p in parts):
        return None
    lx, ly = (int(p).bit_length() - 1 for p in parts)
    return (lx, ly) if how == "xy" else (lx + ly, lx - ly)


def _valid_points(space: SearchSpace, trace: Trace) -> list[dict[str, Any]]:
    valid = []
    for point in space.points():
        why = space.invalid(point)
        if why:
            trace.invalid[point_key(point)] = why
        else:
            valid.append(point)
    return valid


def _tell(study, trial, outcome: Outcome | None, trace: Trace) -> None:
    optuna = _optuna()
    started = time.perf_counter()
    if outcome is not None and outcome.ok:
        study.tell(trial, math.log(outcome.median_s))
    else:
        study.tell(trial, state=optuna.trial.TrialState.FAIL)
    trace.sampler_s += time.perf_counter() - started


def _unseen(valid: list[dict], known: dict[tuple, Outcome], rng: random.Random) -> dict:
    return rng.choice([p for p in valid if point_key(p) not in known])


def _optuna():
    try:
        import optuna
    except ImportError:
        raise GpgpuError("gpgpu tune needs optuna: pip install -e '.[tune]' (or pip install optuna)") from None
    optuna.logging.set_verbosity(optuna.logging.ERROR)
    return optuna
