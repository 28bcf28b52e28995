"""`gpgpu tune`: the search (optuna's samplers over a space with restrictions), the tie set
(gpgpu compare's test against the fastest), evaluations as stored cells with resume, the tuned
cache and `--set AXIS=tuned`. Most of it runs on synthetic timings or the null backend
(tests/null_plugin.py); one small tune runs on PoCL."""

from __future__ import annotations

import os
import sqlite3
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from gpgpu import backends, workloads
from gpgpu.commands.tune import settle_ties, tie_set
from gpgpu.errors import GpgpuError
from gpgpu.harness import matrix as matrix_mod
from gpgpu.harness.tune import cache, settle
from gpgpu.harness.tune.budget import parse_budget
from gpgpu.harness.tune.search import RECIPES, Coding, Outcome, Recipe, search
from gpgpu.harness.tune.session import MEASURE, TuneSession, TuneSettings, find_device
from gpgpu.harness.tune.space import SearchSpace, build_space, point_key
from gpgpu.readout import compare

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
needs_opencl = pytest.mark.skipif(backends.availability("opencl") is not None,
                                  reason=f"OpenCL unavailable: {backends.availability('opencl')}")


def null_env(tmp_path: Path) -> dict[str, str]:
    """The null plugin for this process's workers and subprocesses, and a private cache folder."""
    return {**os.environ, "GPGPU_PLUGINS": "null_plugin", "XDG_CACHE_HOME": str(tmp_path / "cache"),
            "PYTHONPATH": os.pathsep.join(filter(None, [str(HERE), os.environ.get("PYTHONPATH")]))}


def tune(*args, env=None, timeout=300):
    return subprocess.run([sys.executable, "-m", "gpgpu.commands.tune", *args], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=timeout)


# ---- the budget ---------------------------------------------------------------------------------
def test_budget_takes_evaluations_or_a_duration():
    assert parse_budget("30").evaluations == 30
    assert parse_budget("60s").seconds == 60
    assert parse_budget("2.5m").seconds == 150
    assert parse_budget("1h").seconds == 3600


@pytest.mark.parametrize("bad", ["abc", "0", "-3", "10x", "", "5 evals", "0s"])
def test_a_bad_budget_is_a_one_line_error_naming_the_forms(bad):
    with pytest.raises(GpgpuError) as err:
        parse_budget(bad)
    text = str(err.value)
    assert "\n" not in text and "60s" in text and "evaluations" in text


def test_a_bad_budget_on_the_command_line_exits_2_with_one_line(tmp_path):
    result = tune("faults", "--variant", "slow", "--device", "null:cpu", "--set", "delay_ms=0,1",
                  "--budget", "lots", "--db", str(tmp_path / "t.sqlite"), env=null_env(tmp_path))
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("gpgpu: error: --budget 'lots'"), result.stderr


def test_a_negative_settle_is_a_one_line_error(tmp_path):
    result = tune("faults", "--variant", "slow", "--device", "null:cpu", "--set", "delay_ms=0,1",
                  "--settle", "-1", "--db", str(tmp_path / "t.sqlite"), env=null_env(tmp_path))
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("gpgpu: error: --settle -1"), result.stderr


# ---- the tie set, on timings whose answer is known ---------------------------------------------
def synthetic_cell(name: str, median_ms: float, spread: float, seed: int, n: int = 40) -> dict:
    rng = np.random.default_rng(seed)
    samples = list(median_ms * 1e-3 * (1 + spread * rng.standard_normal(n)))
    return {"key": name, "device": "d", "status": "verified", "median_s": float(np.median(samples)),
            "samples": samples, "rel_noise": None, "params": {"p": name}}


def test_the_tie_set_is_the_fastest_and_what_compare_cannot_separate_from_it():
    cells = [synthetic_cell("slow", 1.5, 0.004, 1), synthetic_cell("fast", 1.0, 0.004, 2),
             synthetic_cell("tie", 1.01, 0.004, 3), synthetic_cell("slower", 2.0, 0.004, 4),
             {"key": "skip", "device": "d", "status": "skipped", "median_s": None, "samples": []}]
    ties = tie_set(cells)
    assert [t.cell["key"] for t in ties] == ["fast", "tie"]
    assert ties[0].verdict == "fastest" and ties[1].verdict == "same"
    # the same test gpgpu compare runs calls every point left out slower than the fastest
    for c in cells:
        if c["key"] in ("slow", "slower"):
            assert compare.decide(cells[1]["samples"], c["samples"]).verdict == "slower"


def test_noisy_points_stay_in_the_tie_set():
    """A point 20 % slower but with 15 % spread cannot be told apart: it is a tie, not a loser."""
    cells = [synthetic_cell("fast", 1.0, 0.15, 5), synthetic_cell("noisy", 1.2, 0.15, 6),
             synthetic_cell("far", 3.0, 0.01, 7)]
    assert [t.cell["key"] for t in tie_set(cells)] == ["fast", "noisy"]



# ---- settling the tie set: paired turns against the fastest -----------------------------------
def test_settling_judges_each_contender_by_its_rounds():
    found = {
        "tie": [[1.01, 0.99, 1.02], [1.0, 1.03], [1.02, 1.0]],
        "slower": [[1.3, 1.28], [1.31, 1.29], [1.27, 1.33]],
        "split": [[1.2, 1.2], [0.98, 0.99], [1.2, 1.25]],  # one round against: not shown slower
        "broken": [[1.0], {"error": "does not verify"}],
    }
    verdicts = {v.key: v for v in settle.judge("anchor", found, 0.05)}
    assert verdicts["anchor"].verdict == "fastest"
    assert verdicts["tie"].verdict == "same" and verdicts["slower"].verdict == "slower"
    assert verdicts["slower"].ratio == pytest.approx(1.30, abs=0.01)
    assert verdicts["split"].verdict == "same" and "against" in verdicts["split"].reason
    assert verdicts["broken"].verdict == "unknown" and "does not verify" in verdicts["broken"].reason


def test_a_contender_faster_in_every_round_becomes_the_fastest():
    found = {"quick": [[0.8, 0.82], [0.79, 0.8], [0.81, 0.8]], "tie": [[0.81, 0.8], [0.8, 0.82], [0.8, 0.79]],
             "close": [[0.99, 1.0], [0.97, 1.0], [1.0, 0.98]]}
    order = settle.judge("anchor", found, 0.05)
    assert order[0].key in ("quick", "tie") and order[0].verdict == "fastest"
    verdicts = {v.key: v.verdict for v in order}
    assert verdicts["anchor"] == "slower" and verdicts["close"] == "slower"
    assert {verdicts["quick"], verdicts["tie"]} == {"fastest", "same"}
    # a lead within the threshold leaves the first look's fastest where it was
    assert settle.judge("anchor", {"close": found["close"]}, 0.05)[0].key == "anchor"


def null_slow_cell(n: int, delay_ms: int, median_ms: float, seed: int) -> dict:
    """A first-look cell of the null plugin's slow fixture with samples spread +-40 %: a first look
    cannot tell anything from it, the turns can (each launch sleeps delay_ms)."""
    cell = synthetic_cell(f"n{n}-d{delay_ms}", median_ms, 0.4, seed)
    samples = np.array(cell["samples"]) * (median_ms * 1e-3 / cell["median_s"])  # the median as given
    return {**cell, "samples": list(samples), "median_s": median_ms * 1e-3, "workload": "faults",
            "variant": "slow", "device": "null:cpu", "params": {"n": n, "host_memory": "copy", "delay_ms": delay_ms}}


def test_settling_keeps_the_true_ties_and_drops_what_the_turns_call_slower(tmp_path, monkeypatch):
    for name, value in null_env(tmp_path).items():
        monkeypatch.setenv(name, value)
    cells = [null_slow_cell(1000, 5, 5.0, 1), null_slow_cell(1001, 5, 5.2, 2), null_slow_cell(1000, 7, 5.4, 3),
             null_slow_cell(1000, 12, 5.6, 4)]
    first_look = tie_set(cells)
    assert len(first_look) == 4  # the spread hides the 1.4x and 2.4x points
    kept, line = settle_ties(first_look, 0.05, seed=1, rounds=3, kernel_dir=None)
    assert [t.cell["key"] for t in kept] == ["n1000-d5", "n1001-d5"], line
    assert kept[0].verdict == "fastest" and kept[1].verdict == "same" and kept[1].ratio < 1.05
    assert "2 of them slower" in line

def test_settling_stops_after_a_batch_that_is_all_slower(tmp_path, monkeypatch):
    for name, value in null_env(tmp_path).items():
        monkeypatch.setenv(name, value)
    monkeypatch.setattr(settle, "BATCH", 1)
    cells = [null_slow_cell(1000, 5, 5.0, 1), null_slow_cell(1000, 7, 5.2, 3), null_slow_cell(1000, 12, 5.4, 4)]
    kept, line = settle_ties(tie_set(cells), 0.05, seed=1, rounds=2, kernel_dir=None)
    assert [t.cell["key"] for t in kept] == ["n1000-d5"], line
    assert "1 of the first look's 2 ties timed" in line and "1 further ones left out unsettled" in line


# ---- the search, on a synthetic landscape ----------------------------------------------------
def reduce_space():
    return build_space("reduce", "private", "opencl:fake", {"local_size": ["32", "64", "128", "256"],
                                                            "items_per_thread": ["4", "8", "16", "32"],
                                                            "vector_width": ["4", "8", "16"]})


def landscape_ms(point: dict) -> float:
    """A bowl with its minimum at local_size=64, items_per_thread=16, vector_width=8."""
    return (1.0 + 0.3 * abs(np.log2(point["local_size"] / 64)) + 0.2 * abs(np.log2(point["items_per_thread"] / 16))
            + 0.25 * abs(np.log2(point["vector_width"] / 8)))


def synthetic_evaluator(seen: list):
    def evaluate(point):
        seen.append(dict(point))
        return Outcome("verified", landscape_ms(point) * 1e-3, cost_s=0.01)
    return evaluate


def test_the_search_finds_a_point_of_the_tie_set_in_half_the_space():
    space = reduce_space()
    cells = [synthetic_cell(repr(point_key(p)), landscape_ms(p), 0.05, i) for i, p in enumerate(space.points())]
    ties = {t.cell["key"] for t in tie_set(cells)}
    budget = space.size() // 2
    found = 0
    for seed in range(10):
        seen: list = []
        trace = search(space, "tpe", parse_budget(str(budget)), seed, synthetic_evaluator(seen))
        assert len(seen) == budget == len(trace.steps)
        assert len({point_key(p) for p in seen}) == len(seen)  # no point evaluated twice
        found += repr(point_key(trace.best().point)) in ties
    assert found >= 9


def blur_space():
    """blur/separable-local over its 14 work-group shapes and 3 weight spaces: 42 points."""
    return build_space("blur", "separable-local", "opencl:fake", {"weights": ["constant", "global", "compile-time"]})


@pytest.mark.parametrize("shapes", ["categorical", "xy", "size-aspect"])
def test_the_coding_round_trips_every_point_of_a_space(shapes):
    import optuna

    for space in (blur_space(), reduce_space()):
        coding = Coding(space, shapes)
        distributions = coding.distributions(optuna)
        for point in space.points():
            params = coding.encode(point)
            assert set(params) == set(distributions)
            assert all(distributions[k]._contains(distributions[k].to_internal_repr(v)) for k, v in params.items())
            assert coding.decode(params) == point and coding.exact(params)
    assert (shapes != "categorical") == ("group.0" in Coding(blur_space(), shapes).distributions(optuna))


def test_a_shape_axis_is_two_ordinals_and_a_proposal_between_shapes_decodes_to_the_nearest():
    coding = Coding(blur_space(), "xy")
    ranks = coding.shapes["group"]  # shape -> (rank of log2 width, rank of log2 height)
    assert ranks["1x1"] == (0, 0) and ranks["8x8"][0] < ranks["16x16"][0] < ranks["32x32"][0]
    assert ranks["32x4"][1] < ranks["32x8"][1] < ranks["32x32"][1] and ranks["32x4"][0] == ranks["32x32"][0]
    a, b = coding.levels["group"]
    on = set(ranks.values())
    off = [(i, j) for i in range(len(a)) for j in range(len(b)) if (i, j) not in on]
    assert off  # 14 shapes fill part of the 7 x 5 grid
    for i, j in off:
        params = {"group.0": i, "group.1": j, "weights": "global"}
        assert not coding.exact(params)
        nearest = coding.decode(params)["group"]
        distance = {v: (r[0] - i) ** 2 + (r[1] - j) ** 2 for v, r in ranks.items()}
        assert distance[nearest] == min(distance.values())
    # a str axis that is not a power-of-two shape stays a categorical
    odd = SearchSpace("blur", "separable-local", "opencl:fake",
                      {"group": ("24x8", "8x8"), "pixel": ("r32f", "rgba8")}, {})
    assert Coding(odd, "xy").shapes == {}
    assert Coding(odd, "xy").decode({"group": "24x8", "pixel": "rgba8"}) == {"group": "24x8", "pixel": "rgba8"}


def shape_landscape_ms(point: dict, best=("64x4", "global")) -> float:
    """A bowl in log2 width x log2 height around one shape, times a factor per weight space: one
    point within 5 % of the fastest among the 42."""
    weights = ["constant", "global", "compile-time"]
    x, y = (np.log2(v) for v in map(int, point["group"].split("x")))
    x0, y0 = (np.log2(v) for v in map(int, best[0].split("x")))
    shift = (weights.index(point["weights"]) - weights.index(best[1])) % 3
    return (1 + 0.2 * np.hypot(x - x0, y - y0)) * (1 + 0.25 * shift)


def test_tpe_learns_the_shape_structure_that_a_categorical_hides():
    """On a landscape whose structure is in log2 width and height, tpe (shapes as ordinals, the
    best quarter as its good set) reaches the one point within 5 % in at most a quarter of the
    space, median over 10 fixed seeds; the pre-issue-19 recipe (group a categorical) and random do not."""
    space = blur_space()

    def evaluate(point):
        return Outcome("verified", shape_landscape_ms(point) * 1e-3, cost_s=0.01)

    def median_evaluations(strategy):
        counts = []
        for seed in range(10):
            trace = search(space, strategy, parse_budget(str(space.size())), seed, evaluate)
            assert len({point_key(s.point) for s in trace.steps}) == len(trace.steps)
            counts.append(trace.first_within(1e-3, 0.05).evaluations)
        return float(np.median(counts))

    assert RECIPES["tpe"].shapes == "xy"
    quarter = space.size() / 4
    assert median_evaluations("tpe") <= quarter
    assert median_evaluations(Recipe("tpe")) > quarter and median_evaluations("random") > quarter


def test_invalid_combinations_are_never_evaluated(monkeypatch):
    spec = workloads.get("reduce")
    def rule(cell):
        return "too big" if cell.p["local_size"] * cell.p["items_per_thread"] > 2048 else None
    monkeypatch.setattr(spec, "invalid", rule)
    space = reduce_space()
    valid = [p for p in space.points() if space.invalid(p) is None]
    assert 0 < len(valid) < space.size()
    for strategy in ("random", "tpe", "exhaustive"):
        seen: list = []
        trace = search(space, strategy, parse_budget("1000"), 0, synthetic_evaluator(seen))
        assert all(p["local_size"] * p["items_per_thread"] <= 2048 for p in seen), strategy
        assert len(seen) == len(valid) and len(trace.invalid) == space.size() - len(valid)


def test_problem_axes_take_one_value_and_unknown_axes_are_named():
    with pytest.raises(GpgpuError, match="problem axis n takes one value"):
        build_space("reduce", "private", "d", {"n": ["2^10", "2^12"], "local_size": ["32", "64"]})
    with pytest.raises(GpgpuError, match="valid: .*local_size"):
        build_space("reduce", "private", "d", {"group": ["8x8"]})
    with pytest.raises(GpgpuError, match="nothing to search"):
        build_space("reduce", "private", "d", {})


# ---- evaluations are stored cells; resume; the cache and --set AXIS=tuned ----------------------
NULL_ARGS = ("faults", "--variant", "slow", "--device", "null:cpu", "--set", "delay_ms=0,1,2,3,4,6",
             "--set", "host_memory=copy,pinned", "--strategy", "random", "--cell-budget", "0.03")


def stored(db: Path) -> dict[str, tuple]:
    rows = sqlite3.connect(db).execute("SELECT key, id, measured_at, status FROM cells").fetchall()
    return {key: (ident, at, status) for key, ident, at, status in rows}


def test_every_evaluated_point_is_a_stored_cell_and_a_resume_measures_only_new_ones(tmp_path):
    db, env = tmp_path / "t.sqlite", null_env(tmp_path)
    first = tune(*NULL_ARGS, "--budget", "5", "--db", str(db), env=env)
    assert first.returncode == 0, first.stderr
    cells = stored(db)
    assert len(cells) == 5 and "5 measured now" in first.stdout
    statuses = {s for _, _, s in cells.values()}
    assert statuses <= {"verified", "skipped"}
    skipped = sqlite3.connect(db).execute("SELECT reason FROM cells WHERE status='skipped'").fetchall()
    assert all("only copies" in r[0] for r in skipped)  # a device limit at setup: recorded, not failed
    assert "tie set:" in first.stdout and "fastest" in first.stdout

    again = tune("--resume", "--budget", "9", "--db", str(db), env=env)
    assert again.returncode == 0, again.stderr
    assert "4 measured now, 5 from the stored run" in again.stdout
    after = stored(db)
    assert len(after) == 9 and all(after[k] == v for k, v in cells.items())  # the first five untouched

    show = subprocess.run([sys.executable, "-m", "gpgpu", "show", str(db)], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=120)
    assert show.returncode == 0 and "faults/slow" in show.stdout and "9 " not in show.stderr


def test_an_interrupted_tune_resumes_without_measuring_stored_points(tmp_path, monkeypatch):
    for key, value in null_env(tmp_path).items():
        monkeypatch.setenv(key, value)
    import null_plugin  # noqa: F401 - registers the null backend

    device = find_device("null:cpu", ("null",))
    space = build_space("faults", "slow", "null:cpu", {"delay_ms": ["0", "1", "2", "3", "4", "5"]})
    settings = TuneSettings(space, "tpe", parse_budget("5"), 7, {**MEASURE, "budget_s": 0.02})
    db = str(tmp_path / "t.sqlite")
    session = TuneSession(db, settings, device, ["tune"])

    def interrupt_after_two(point, calls=[]):
        if len(calls) == 2:
            raise KeyboardInterrupt
        calls.append(point)
        return session.evaluate(point)

    with pytest.raises(KeyboardInterrupt):
        search(space, settings.strategy, settings.budget, settings.seed, interrupt_after_two)
    session.finish("interrupted")
    assert session.measured == 2

    resumed = TuneSession(db, settings, device, ["tune"], resume=session.run_id)
    trace = search(space, settings.strategy, settings.budget, settings.seed, resumed.evaluate)
    resumed.finish("complete")
    assert len(trace.steps) == 5 and resumed.measured == 3  # the two stored points were not measured again
    assert sum(s.outcome.reused for s in trace.steps) == 2


def test_the_cache_round_trips_and_tuned_resolves(tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    import null_plugin  # noqa: F401 - registers the null backend

    space = build_space("faults", "slow", "null:cpu", {"delay_ms": ["0", "1", "2"], "host_memory": ["copy", "pinned"]})
    points = [{"point": {"host_memory": "copy", "delay_ms": d}, "median_s": (d + 1) * 1e-3} for d in (2, 0, 1)]
    cache.store("fp-1", "null:cpu", space, points[1]["point"], points[1:2], points, "t.sqlite#1")
    assert cache.entries("fp-1", "faults", "slow")[0]["best"] == {"host_memory": "copy", "delay_ms": 0}

    matrix = matrix_mod.Matrix("test", sweeps={"faults": [{"variants": ["slow"], "backends": ["null"]}]})
    selection = matrix_mod.Selection(overrides={"delay_ms": ["tuned"]}, fingerprints={"null:cpu": "fp-1"})
    selection.validate(matrix, ["null:cpu"])
    cells = matrix_mod.expand(matrix, ["null:cpu"], selection)
    assert [c.p["delay_ms"] for c in cells] == [0]
    # an explicit value of another searched axis picks the fastest point that agrees with it
    both = matrix_mod.Selection(overrides={"delay_ms": ["tuned"], "host_memory": ["copy"]},
                                fingerprints={"null:cpu": "fp-1"})
    assert [c.p["delay_ms"] for c in matrix_mod.expand(matrix, ["null:cpu"], both)] == [0]

    other_problem = matrix_mod.Selection(overrides={"delay_ms": ["tuned"], "n": ["77"]},
                                         fingerprints={"null:cpu": "fp-1"})
    with pytest.raises(GpgpuError, match="no tuned delay_ms for faults/slow on null:cpu at n=77"):
        matrix_mod.expand(matrix, ["null:cpu"], other_problem)
    other_device = matrix_mod.Selection(overrides={"delay_ms": ["tuned"]}, fingerprints={"null:cpu": "fp-2"})
    with pytest.raises(GpgpuError, match="gpgpu tune faults --variant slow"):
        matrix_mod.expand(matrix, ["null:cpu"], other_device)
    with pytest.raises(GpgpuError, match="only launch and memory axes are tuned"):
        matrix_mod.Selection(overrides={"n": ["tuned"]}).validate(matrix, ["null:cpu"])


def test_gpgpu_run_uses_the_tuned_shape(tmp_path):
    """End to end: a tune caches its fastest point, `gpgpu run --set delay_ms=tuned` runs it."""
    db, env = tmp_path / "t.sqlite", null_env(tmp_path)
    first = tune("faults", "--variant", "slow", "--device", "null:cpu", "--set", "delay_ms=0,5,10",
                 "--strategy", "exhaustive", "--cell-budget", "0.03", "--db", str(db), env=env)
    assert first.returncode == 0, first.stderr
    (tmp_path / "m.toml").write_text('[[faults]]\nvariants = ["slow"]\nbackends = ["null"]\n')
    run = subprocess.run([sys.executable, "-m", "gpgpu", "run", "--matrix", str(tmp_path / "m.toml"), "--no-ceilings",
                          "--set", "delay_ms=tuned", "--db", str(tmp_path / "r.sqlite"), "--budget", "0.05"],
                         cwd=ROOT, env=env, capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr
    params = sqlite3.connect(tmp_path / "r.sqlite").execute("SELECT params FROM cells").fetchall()
    assert params == [('{"n": 1000, "host_memory": "copy", "delay_ms": 0}',)]


# ---- one real tune on PoCL --------------------------------------------------------------------
@needs_opencl
def test_a_small_pocl_tune(tmp_path):
    db = tmp_path / "t.sqlite"
    env = {**os.environ, "XDG_CACHE_HOME": str(tmp_path / "cache")}
    result = tune("reduce", "--variant", "private", "--device", "opencl", "--set", "n=2^16",
                  "--set", "local_size=32,64", "--set", "vector_width=4,8", "--strategy", "tpe", "--budget", "3",
                  "--cell-budget", "0.05", "--db", str(db), env=env)
    assert result.returncode == 0, result.stderr
    assert "tie set:" in result.stdout and "fastest" in result.stdout
    cells = stored(db)
    assert len(cells) == 3 and {s for _, _, s in cells.values()} == {"verified"}
    assert list((tmp_path / "cache" / "gpgpu-bench" / "tuned").glob("*.json"))
