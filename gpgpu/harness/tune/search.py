"""The search loop: an optuna sampler proposes points of a SearchSpace, an evaluator answers them.

The sampler is optuna's (RandomSampler, TPESampler; exhaustive enqueues every point in order), so
no optimiser is written here. What this loop adds is what a benchmark needs around it:

- a point Workload.invalid rules out is told to the sampler as failed and never evaluated;
- a point already answered is not evaluated again (samplers repeat themselves in small spaces):
  the sampler is told "failed" for the repeat, so its model is not skewed by duplicates, and after
  STALL repeats in a row the next trial is an unseen point drawn from the seeded generator;
- a point the device skipped or failed (a work-group too large) counts as evaluated and is told
  as failed: TPE leaves failed trials out of its model.

Numeric axes are ordinals to the sampler (Coding). The objective is log(median seconds): rank-based
TPE does not care, a GP would.
Evaluations are counted as points sent to the evaluator; seconds as the evaluator's stated cost
(a measurement's wall time, or the stored wall time when replaying) plus the sampler's own time.
"""

from __future__ import annotations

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


def make_sampler(strategy: str, seed: int):
    optuna = _optuna()
    check_strategy(strategy)
    if strategy == "tpe":
        # few startup trials: the spaces here are tens of points, and the budget a quarter of them
        with warnings.catch_warnings():  # multivariate TPE is "experimental" in optuna's terms
            warnings.simplefilter("ignore")
            return optuna.samplers.TPESampler(seed=seed, n_startup_trials=5, multivariate=True)
    return optuna.samplers.RandomSampler(seed=seed)  # exhaustive: every trial is enqueued


def search(space: SearchSpace, strategy: str, budget: Budget, seed: int, evaluate: Evaluator,
           on_step: Callable[[Step], None] | None = None) -> Trace:
    """Ask, evaluate, tell until the budget is spent or every valid point is known."""
    optuna = _optuna()
    study = optuna.create_study(direction="minimize", sampler=make_sampler(strategy, seed))
    coding = Coding(space)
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
    powers of two, so the index is their log), any other axis as a categorical of its values."""

    def __init__(self, space: SearchSpace):
        self.ordered = {name: sorted(values) for name, values in space.axes.items()
                        if all(isinstance(v, int) and not isinstance(v, bool) for v in values)}
        self.axes = space.axes

    def distributions(self, optuna) -> dict[str, Any]:
        return {name: (optuna.distributions.IntDistribution(0, len(self.ordered[name]) - 1) if name in self.ordered
                       else optuna.distributions.CategoricalDistribution(list(values)))
                for name, values in self.axes.items()}

    def encode(self, point: dict[str, Any]) -> dict[str, Any]:
        return {name: self.ordered[name].index(v) if name in self.ordered else v for name, v in point.items()}

    def decode(self, params: dict[str, Any]) -> dict[str, Any]:
        return {name: self.ordered[name][params[name]] if name in self.ordered else params[name] for name in self.axes}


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
