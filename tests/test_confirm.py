"""`gpgpu compare --confirm`: suspects are measured again, A's code and B's in turns, and a verdict
stands only when every round agrees. Synthetic rounds for the rule; live runs for the whole path:
two runs of the same code confirm no slower cell at 10%, and a slowdown of about 1.25x planted in
one OpenCL kernel (a kernels tree given by --kernel-dir; 1.22-1.30x in paired rounds on PoCL at
2^24) is caught at 10 %; the same for about 1.3x planted in GLSL's vec4 reduce. Both runs' code is
this gpgpu package, so the rounds are paired (one process, both sides' kernels in turns)."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from gpgpu import backends
from gpgpu.commands import confirm
from gpgpu.harness import provenance
from gpgpu.readout.compare import Decision, Row

ROOT = Path(__file__).resolve().parent.parent
MS = 1e-3


def gpgpu(*args, timeout=600):
    return subprocess.run([sys.executable, "-m", "gpgpu", *args], cwd=ROOT, capture_output=True, check=False,
                          text=True, timeout=timeout)


# ---- the rule, on synthetic rounds -------------------------------------------------------------------
def run_here(cells) -> dict:
    """A run whose code is this checkout's (so --confirm measures it here)."""
    return {"provenance": {"code": {"fingerprint": provenance.code_fingerprint()}}, "seed": 1, "cells": cells,
            "matrix": {}}


def cell(key="reduce/x", samples=None):
    return {"key": key, "workload": "reduce", "variant": "vec4", "device": "opencl:x", "status": "verified",
            "params": {"n": 2**20}, "samples": samples or [MS] * 10}


def suspect(verdict="slower", ratio=1.5, p=1e-4, floor=0.1):
    return Row("reduce/x", verdict, "first look", device="opencl:x",
               decision=Decision(verdict, "first look", ratio=ratio, p_value=p, floor=floor))


def rounds_measurer(times_a, times_b, spread=0.02, seed=0):
    """A measurer whose k-th call for side A returns samples around times_a[k] (B likewise)."""
    rng = np.random.default_rng(seed)
    calls = {"A": 0, "B": 0}

    def measure(code, cells, seed_, where):
        k = calls[code.side]
        calls[code.side] += 1
        centre = (times_a if code.side == "A" else times_b)[k]
        return {c["key"]: list(centre * (1 + spread * rng.uniform(0, 1, 12))) for c in cells}

    return measure, calls


def test_rounds_that_overlap_are_not_reproduced():
    measure, calls = rounds_measurer([1.0 * MS, 1.3 * MS, 1.0 * MS], [1.25 * MS, 1.0 * MS, 1.3 * MS])
    [row] = confirm.confirm([suspect()], run_here([cell()]), run_here([cell()]), 0.1, rounds=3, measurer=measure)
    assert calls == {"A": 3, "B": 3}
    assert row.verdict == "same" and not row.extra["confirmed"]
    assert row.reason.startswith("not reproduced (first slower")


def test_every_round_apart_and_beyond_the_threshold_is_confirmed():
    measure, _ = rounds_measurer([1.0 * MS, 1.05 * MS, 1.0 * MS], [1.3 * MS, 1.35 * MS, 1.32 * MS])
    [row] = confirm.confirm([suspect()], run_here([cell()]), run_here([cell()]), 0.1, rounds=3, measurer=measure)
    assert row.verdict == "slower" and row.extra["confirmed"] and row.reason.startswith("confirmed")
    assert row.extra["ratio"] == pytest.approx(1.3, rel=0.05)


def test_apart_but_within_the_threshold_is_not_a_regression():
    measure, _ = rounds_measurer([1.0 * MS] * 3, [1.06 * MS] * 3, spread=0.001)
    [row] = confirm.confirm([suspect()], run_here([cell()]), run_here([cell()]), 0.1, rounds=3, measurer=measure)
    assert row.verdict == "same"


def test_a_real_slowdown_hidden_under_a_noise_floor_is_a_suspect_and_caught():
    hidden = suspect("same", ratio=1.3, p=1e-3, floor=0.8)  # significant, beyond 10%, inside an 80% floor
    quiet = Row("reduce/y", "same", "", decision=Decision("same", "", ratio=1.02, p_value=0.5, floor=0.1))
    assert confirm.suspects([hidden, quiet], 0.1) == [hidden]
    measure, _ = rounds_measurer([1.0 * MS] * 3, [1.3 * MS] * 3)
    [row, _] = confirm.confirm([hidden, quiet], run_here([cell()]), run_here([cell(), cell("reduce/y")]), 0.1,
                               rounds=3, measurer=measure)
    assert row.verdict == "slower" and "first same" in row.reason


def paired_rounds(ratios, base=MS):
    """Paired rounds (commands/paired.py's output for one cell): each process's turns a side."""
    return [{"A": [base * 1.2, base, base * 1.1], "B": [base * r * 1.3, base * r, base * r * 1.05]} for r in ratios]


def test_paired_rounds_all_beyond_one_and_past_the_threshold_are_confirmed():
    row = suspect(verdict="same", ratio=1.3, p=0.11, floor=4.13)
    confirm._judge_paired(row, paired_rounds([1.28, 1.31, 1.33]), threshold=0.10)
    assert row.verdict == "slower" and row.extra["confirmed"] and row.extra["paired_ratios"] == pytest.approx(
        [1.28, 1.31, 1.33])
    assert row.reason.startswith("confirmed (first same B/A 1.300, floor 413%): 3 rounds, A's and B's kernels")


def test_one_paired_round_of_five_against_does_not_hide_a_real_slowdown_but_two_do():
    row = suspect(verdict="same", ratio=1.1, p=0.3, floor=1.0)
    confirm._judge_paired(row, paired_rounds([1.43, 1.64, 0.98, 1.61, 1.49]), threshold=0.10)  # llvmpipe, a 1.3 x plant
    assert row.verdict == "slower" and "1 against" in row.reason
    row = suspect(verdict="same", ratio=1.1, p=0.3, floor=1.0)
    confirm._judge_paired(row, paired_rounds([1.43, 0.97, 0.98, 1.61, 1.49]), threshold=0.10)
    assert row.verdict == "same" and "2 against" in row.reason
    row = suspect(verdict="same", ratio=1.1, p=0.3, floor=1.0)
    confirm._judge_paired(row, paired_rounds([1.43, 0.98, 1.61]), threshold=0.10)  # under 5 rounds: all must agree
    assert row.verdict == "same"


def test_paired_rounds_of_the_same_code_are_not_a_regression():
    for ratios in ([0.97, 1.04, 1.02], [1.12, 1.14, 0.99], [1.06, 1.08, 1.07]):  # one below 1; all within 10 %
        row = suspect(verdict="slower", ratio=1.4)
        confirm._judge_paired(row, paired_rounds(ratios), threshold=0.10)
        assert row.verdict == "same" and row.extra["confirmed"] is False, (ratios, row.reason)


def test_a_paired_round_that_did_not_measure_leaves_the_verdict_unconfirmed():
    row = suspect()
    confirm._judge_paired(row, [*paired_rounds([1.3]), {"error": "B's kernels do not verify: max error 3"}], 0.10)
    assert row.verdict == "slower" and row.extra["confirmed"] is None
    assert row.reason.endswith("not confirmed: a paired round did not measure: B's kernels do not verify: max error 3")


def test_paired_suspects_take_a_difference_the_first_test_could_not_call_or_could_not_see():
    hidden = suspect(verdict="same", ratio=1.31, p=0.11, floor=0.08)  # beyond 10 %, not significant
    blind = suspect(verdict="same", ratio=0.81, p=0.2, floor=1.40)  # llvmpipe's 1.3 x plant, one first look
    within = suspect(verdict="same", ratio=1.05, p=0.11, floor=0.08)  # within 10 % and seen clearly
    assert confirm.suspects([hidden, blind, within], 0.10) == []
    assert confirm.suspects([hidden, blind, within], 0.10, paired=True) == [hidden, blind]


def test_paired_suspects_take_a_cell_too_slow_for_its_first_look_to_judge():
    """A cell with 4 samples a side is unknown to the first test; paired rounds sample it themselves
    (a cell unknown because a side skipped is not measured again)."""
    undersampled = Row("reduce/x", "unknown", "too few", device="opencl:x",
                       decision=Decision("unknown", "too few samples (4 in A, 3 in B; need 5)"))
    skipped = Row("reduce/y", "unknown", "skipped in B", device="opencl:x")
    assert confirm.suspects([undersampled, skipped], 0.10) == []
    assert confirm.suspects([undersampled, skipped], 0.10, paired=True) == [undersampled]
    confirm._judge_paired(undersampled, paired_rounds([1.01, 0.99]), threshold=0.10)
    assert undersampled.verdict == "same" and undersampled.extra["confirmed"] is False, undersampled.reason


def test_two_first_paired_rounds_within_half_the_threshold_end_the_cell_there(monkeypatch):
    cells = [cell("reduce/x"), cell("reduce/y")]
    calls = []

    def fake(root, cs, kernel_dirs, seed, scratch):
        calls.append([c["key"] for c in cs])
        return {c["key"]: paired_rounds([1.3 if c["key"] == "reduce/x" else 1.02])[0] for c in cs}

    monkeypatch.setattr(confirm, "measure_paired", fake)
    codes = [confirm.Code("A", ROOT, "this checkout"), confirm.Code("B", ROOT, "this checkout")]
    found = confirm._measure_paired_rounds(codes, cells, 1, 5, 0.10, ROOT, lambda text: None)
    assert calls == [["reduce/x", "reduce/y"]] * 2 + [["reduce/x"]] * 3
    assert len(found["reduce/x"]) == 5 and len(found["reduce/y"]) == 2


def test_code_not_at_hand_leaves_the_verdict_marked_unconfirmed():
    old = {"provenance": {}, "seed": 1, "cells": [cell()], "matrix": {}}
    never = lambda *a: pytest.fail("nothing to measure with")  # noqa: E731
    [row] = confirm.confirm([suspect()], old, old, 0.1, rounds=2, measurer=never)
    assert row.verdict == "slower" and "not confirmed: neither run's code is at hand" in row.reason
    assert "no code fingerprint" in row.reason


def test_a_commit_that_does_not_exist_is_named(tmp_path):
    run = {"provenance": {"code": {"fingerprint": "0" * 16}, "commit": {"id": "f" * 40, "dirty": False}}}
    code = confirm.locate_code(run, "A", tmp_path)
    assert code.root is None and "cannot be checked out" in code.how


def test_the_matrix_of_exactly_the_suspects():
    text = confirm.matrix_toml([cell(), {**cell(), "variant": "coarsened", "params": {"n": 4, "op": "sum"}}],
                               {"budget_s": 0.1})
    import tomllib

    data = tomllib.loads(text)
    assert data["measure"] == {"budget_s": 0.1}
    assert data["reduce"] == [{"variants": ["vec4"], "backends": ["opencl"], "n": [2**20]},
                              {"variants": ["coarsened"], "backends": ["opencl"], "n": [4], "op": ["sum"]}]


# ---- live: the same code, and a planted slowdown -----------------------------------------------------
LIVE_MATRIX = """
[measure]
budget_s = 0.15
min_samples = 10
warmup = 2

[[reduce]]
variants = ["vec4", "coarsened"]
backends = ["opencl"]
n = ["2^24"]
op = ["sum"]
local_size = [64]
items_per_thread = [16]
access = ["strided", "contiguous"]
"""

VEC4_LOOP_END = """        if (i < n4) acc = COMBINE(acc, LOAD4(i));
    }
    float value = COMBINE(COMBINE(acc.x, acc.y), COMBINE(acc.z, acc.w));"""
# The plant: a work-item's loads once again, in a dependent chain, through a volatile pointer (a
# compiler may not merge them with the loads before: on Intel's CPU OpenCL a plain repeat of the
# same loads cost nothing, most likely merged). Paired rounds (one process timing A's and B's kernels in
# turns; both runs are this gpgpu package, B with --kernel-dir) read it 1.22-1.31 x on Debian's PoCL
# 3.1 here (2026-12-25, Zen 5 VM), strided and contiguous alike, where separate runs of the
# unchanged code spread up to 2.7 x: in 6 trials of the two tests below (fresh runs each, the plant
# then without `volatile`, which PoCL did not merge) and one with it, the plant was confirmed slower
# in every one at 10 % and the same code never was.
OPENCL_PLANT_REPEATS = 1
PLANTED = f"""        if (i < n4) acc = COMBINE(acc, LOAD4(i));
    }}
    float planted = 0.0f;  // the loads again, kept alive by a test that is never true
    for (int rep = 0; rep < {OPENCL_PLANT_REPEATS}; ++rep) {{
        for (int k = 0; k < ITEMS_PER_THREAD; ++k) {{
            const size_t i = ELEMENT(gid, k, stride);
            if (i < n4) planted = planted * 1.0001f + ((volatile const __global float4*)x)[i].x;
        }}
    }}
    float value = COMBINE(COMBINE(acc.x, acc.y), COMBINE(acc.z, acc.w));
    if (planted == 12345.678f) value += 1e-30f;"""


def planted_runs(tmp: Path, backend: str, kernel: str, anchor: str, planted_text: str, matrix_text: str) -> Path:
    """Three runs of `matrix_text` in one database: this checkout twice, then a kernels tree whose
    kernels/<kernel> has `anchor` replaced by the planted slowdown (skipped without `backend`)."""
    if backends.availability(backend) is not None:
        pytest.skip(f"{backend} is not available here: {backends.availability(backend)}")
    planted = tmp / "kernels"
    shutil.copytree(ROOT / "kernels", planted)
    source = (planted / kernel).read_text()
    assert source.count(anchor) == 1, f"kernels/{kernel} changed: update the planted slowdown"
    (planted / kernel).write_text(source.replace(anchor, planted_text))
    matrix, db = tmp / "m.toml", tmp / "r.sqlite"
    matrix.write_text(matrix_text)
    for extra in ([], [], ["--kernel-dir", str(planted)]):
        made = gpgpu("run", "--matrix", str(matrix), "--no-ceilings", "--db", str(db), *extra)
        assert made.returncode == 0, made.stderr
    return db


def planted_and_untouched(result) -> tuple[list[dict], list[dict]]:
    """compare --json's cells of the planted kernel (vec4) and of the untouched one (coarsened)."""
    cells = {c["label"]: c for c in json.loads(result.stdout)["cells"]}
    vec4 = [c for label, c in cells.items() if label.startswith("reduce/vec4")]
    others = [c for label, c in cells.items() if label.startswith("reduce/coarsened")]
    assert vec4 and others
    return vec4, others


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    return planted_runs(tmp_path_factory.mktemp("confirm"), "opencl", "reduce/reduce.cl", VEC4_LOOP_END, PLANTED,
                        LIVE_MATRIX)


def test_the_same_code_twice_confirms_no_slower_cell(runs):
    result = gpgpu("compare", f"{runs}#1", f"{runs}#2", "--fail-on", "slower:10%", "--confirm", "5", "--json")
    data = json.loads(result.stdout)
    assert not [c for c in data["cells"] if c["verdict"] == "slower"], data["counts"]
    assert result.returncode == 0, result.stderr


def test_a_planted_slowdown_is_confirmed(runs):
    """About 1.25 x planted in OpenCL's vec4 reduce is caught at the CI gate's 10 %, the untouched
    coarsened kernel of the same runs is not called slower."""
    result = gpgpu("compare", f"{runs}#1", f"{runs}#3", "--fail-on", "slower:10%", "--confirm", "5", "--json")
    vec4, others = planted_and_untouched(result)
    assert all(c["verdict"] == "slower" and c["extra"].get("confirmed") for c in vec4), \
        [(c["verdict"], c["reason"]) for c in vec4]
    assert not [c for c in others if c["verdict"] == "slower"], [c["reason"] for c in others]
    assert result.returncode == 1


# ---- live, paired: the same gpgpu package, a planted GLSL kernel (llvmpipe here, any GL in CI) -----------
# strided only: re-reading its own contiguous chunk is cheap from cache, so there the plant is 1.1-1.4 x
GLSL_MATRIX = (LIVE_MATRIX.replace('backends = ["opencl"]', 'backends = ["glsl"]')
               .replace('n = ["2^24"]', 'n = ["2^20"]')
               .replace('access = ["strided", "contiguous"]', 'access = ["strided"]'))
GLSL_VEC4_TAIL = """        if (i < n) acc = COMBINE(acc, LOAD(i));
    }
    float value = COMBINE(COMBINE(acc.x, acc.y), COMBINE(acc.z, acc.w));
    if (gid == 0u) value = scalar_tail(value);"""
# The plant: a work-item's loads once again, in a dependent chain: 1.26-1.46 x the vec4 kernel's time
# on llvmpipe at 2^20, measured in separate runs whose own spread for unchanged code was 15 %; paired
# rounds read it 1.32-1.42 in most processes and ~0.96 in about one of eight. PLANT_REPEATS = 1 is
# that plant: the test below caught it in 8 of 8 trials on this VM (2026-12-25). CI takes 2 (the
# loads twice again: 1.20-1.44 in 3 paired processes, its other turns' reads hit the cache), a
# margin on the 10 % threshold, not a different kind of change.
PLANT_REPEATS = 2
GLSL_PLANTED = """        if (i < n) acc = COMBINE(acc, LOAD(i));
    }
    float planted = 0.0;  // the loads again, kept alive by a test that is never true
    for (int k = 0; k < PLANT_REPEATS * ITEMS_PER_THREAD; ++k) {
        uint i = ELEMENT(gid, k, stride);
        if (i < n) planted = planted * 1.0001 + LOAD(i).x;
    }
    float value = COMBINE(COMBINE(acc.x, acc.y), COMBINE(acc.z, acc.w));
    if (planted == 12345.678) value += 1e-30;
    if (gid == 0u) value = scalar_tail(value);"""


@pytest.fixture(scope="module")
def glsl_runs(tmp_path_factory):
    return planted_runs(tmp_path_factory.mktemp("confirm-glsl"), "glsl", "reduce/reduce.comp", GLSL_VEC4_TAIL,
                        GLSL_PLANTED.replace("PLANT_REPEATS", str(PLANT_REPEATS)), GLSL_MATRIX)


def test_paired_rounds_of_the_same_code_confirm_no_slower_cell(glsl_runs):
    result = gpgpu("compare", f"{glsl_runs}#1", f"{glsl_runs}#2", "--fail-on", "slower:10%", "--confirm", "5",
                   "--json")
    data = json.loads(result.stdout)
    assert not [c for c in data["cells"] if c["verdict"] == "slower"], [c["reason"] for c in data["cells"]]
    assert result.returncode == 0, result.stderr


def test_paired_rounds_catch_a_planted_slowdown_at_10_percent(glsl_runs):
    """A slowdown planted in one kernel is caught at --fail-on slower:10% (see PLANT_REPEATS: about
    1.3 x is caught in most trials here, the CI plant is larger)."""
    result = gpgpu("compare", f"{glsl_runs}#1", f"{glsl_runs}#3", "--fail-on", "slower:10%", "--confirm", "5",
                   "--json")
    vec4, others = planted_and_untouched(result)
    assert all(c["verdict"] == "slower" and c["extra"].get("confirmed") for c in vec4), \
        [(c["verdict"], c["reason"]) for c in vec4]
    assert not [c for c in others if c["verdict"] == "slower"], [c["reason"] for c in others]
    assert result.returncode == 1


def test_runs_store_the_code_they_ran(runs):
    from gpgpu.harness import results

    first, planted = (results.load(results.parse_run_ref(f"{runs}#{i}", None)) for i in (1, 3))
    assert first["provenance"]["code"]["fingerprint"] == provenance.code_fingerprint()
    assert planted["provenance"]["code"]["fingerprint"] != first["provenance"]["code"]["fingerprint"]
    assert planted["provenance"]["code"]["kernel_dir"].endswith("kernels")
    assert "kernel_dir" not in first["provenance"]["code"]  # the default tree is not pinned to a path
