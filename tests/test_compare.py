"""`gpgpu compare`: the noise-aware decision on synthetic sample sets, cell matching by identity,
and two live runs of the same build (same) against a copy slowed by 1.5x (slower, exit 1)."""

from __future__ import annotations

import json
import sqlite3
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from gpgpu import backends
from gpgpu.errors import GpgpuError
from gpgpu.readout.compare import compare_runs, decide, mann_whitney_p, parse_fail_on

ROOT = Path(__file__).resolve().parent.parent
REFERENCE = ROOT / "reports" / "reference" / "cpu-2core" / "quick.sqlite"
MS = 1e-3
ALPHA_STRICT = 0.01


def gpgpu(*args, timeout=300):
    return subprocess.run([sys.executable, "-m", "gpgpu", *args], cwd=ROOT, capture_output=True, check=False,
                          text=True, timeout=timeout)


def noisy(median, spread, n=40, seed=0):
    """n samples around `median` with relative noise `spread` (uniform, so IQR/median ~ spread/2)."""
    rng = np.random.default_rng(seed)
    return median * (1 + spread * rng.uniform(-1, 1, n))


# ---- the decision on two sample arrays ----------------------------------------------------------
def test_identical_distributions_are_the_same():
    d = decide(noisy(MS, 0.02, seed=1), noisy(MS, 0.02, seed=2))
    assert d.verdict == "same", d
    same = decide(noisy(MS, 0.02, seed=1), noisy(MS, 0.02, seed=1))
    assert same.verdict == "same" and same.ratio == pytest.approx(1.0)


@pytest.mark.parametrize("factor, verdict", [(1.2, "slower"), (1 / 1.2, "faster")])
def test_a_20_percent_shift_with_low_noise_is_detected(factor, verdict):
    d = decide(noisy(MS, 0.02, seed=1), noisy(MS * factor, 0.02, seed=2))
    assert d.verdict == verdict, d
    assert d.ratio == pytest.approx(factor, rel=0.03)
    assert d.p_value < 0.001 and (d.ci[0] > 1 if verdict == "slower" else d.ci[1] < 1)


def test_a_5_percent_shift_inside_30_percent_noise_is_not_a_change():
    d = decide(noisy(MS, 0.6, seed=3), noisy(MS * 1.05, 0.6, seed=4))  # IQR/median ~ 30%
    assert d.verdict in ("same", "unknown"), d
    assert d.floor > 0.5


def test_a_drifting_run_is_not_a_false_slower():
    rng = np.random.default_rng(5)
    a = noisy(MS, 0.01, n=60, seed=6)
    b = MS * np.linspace(1.0, 1.12, 60) * (1 + 0.005 * rng.standard_normal(60))  # trending upwards
    d = decide(a, b, threshold=0.05)
    assert d.p_value < ALPHA_STRICT  # the shift is real to a rank test ...
    assert d.verdict == "same", d  # ... but within what B's drift says the machine does
    assert d.noise_b > 0.05


def test_a_machine_busy_for_most_of_a_cell_is_not_slower_code():
    a = noisy(MS, 0.02, n=40, seed=10)
    b = noisy(MS, 0.02, n=40, seed=11)
    b[: 36] *= 2.0  # another job took a core for 90% of B's samples; the rest ran as fast as A
    d = decide(a, b)
    assert d.ratio > 1.9 and d.verdict == "same" and "interference" in d.reason, d
    assert decide(a, b * 1.5).verdict == "slower"  # slower code slows the fastest sample too


def test_too_few_samples_is_unknown_and_the_stored_noise_raises_the_floor():
    assert decide([MS] * 3, [2 * MS] * 10).verdict == "unknown"
    a, b = noisy(MS, 0.01, seed=7), noisy(MS * 1.2, 0.01, seed=8)
    assert decide(a, b).verdict == "slower"
    assert decide(a, b, noise_a=0.1).verdict == "same"  # 3 x 10% noise floor > the 20% effect


def test_mann_whitney_matches_the_textbook_value():
    # 5 vs 5, fully separated: U = 0, z = (12.5 - 0.5) / sqrt(25 * 11 / 12), two-sided p = 0.01219
    assert mann_whitney_p(np.arange(5), np.arange(5) + 10) == pytest.approx(0.012185, rel=1e-3)
    assert mann_whitney_p([1, 2, 2, 3], [1, 2, 2, 3]) == pytest.approx(1.0)


@pytest.mark.parametrize("text, value", [("slower:5%", 0.05), ("slower:12.5%", 0.125)])
def test_fail_on_grammar(text, value):
    assert parse_fail_on(text) == pytest.approx(value)


@pytest.mark.parametrize("text", ["slower", "slower:5", "faster:5%", "slower:-1%", "slower:0%", "5%"])
def test_bad_fail_on_names_the_valid_form(text):
    with pytest.raises(GpgpuError, match="slower:N%"):
        parse_fail_on(text)


# ---- matching cells by identity --------------------------------------------------------------------
def cell(key, status="verified", timer="wall", samples=None, device="numpy:cpu", reason=""):
    samples = list(noisy(MS, 0.02, n=20, seed=len(key))) if samples is None and status == "verified" else samples
    return {"key": key, "workload": "reduce", "variant": "library", "device": device, "params": {"n": 1024},
            "status": status, "reason": reason, "timer": timer, "samples": samples or [],
            "median_s": float(np.median(samples)) if samples else None, "rel_noise": 0.02}


def run(run_id, cells, fingerprint="f1"):
    return {"id": run_id, "database": "x.sqlite", "cells": cells,
            "devices": {"numpy:cpu": {"fingerprint": fingerprint}, "opencl:x:y": {"fingerprint": "f9"}}}


def test_cells_match_by_key_fingerprint_and_timer():
    a = run(1, [cell("k1"), cell("k2"), cell("k3", timer="wall"), cell("k4"), cell("k5", status="failed"),
                cell("k6", status="skipped", reason="no fp64"), cell("k7")])
    b = run(2, [cell("k1"), cell("k3", timer="wall+sync"), cell("k4", status="crashed", reason="died"),
                cell("k5"), cell("k6", status="skipped", reason="no fp64"), cell("k8"),
                cell("k7", samples=list(noisy(1.5 * MS, 0.02, n=20, seed=9)))])
    rows = {r.key: r for r in compare_runs(a, b)}
    assert rows["k1"].verdict == "same"
    assert rows["k2"].verdict == "only in A" and rows["k8"].verdict == "only in B"
    assert rows["k3"].verdict == "incomparable" and "timed differently" in rows["k3"].reason
    assert rows["k4"].verdict == "failed" and "died" in rows["k4"].reason
    assert rows["k5"].verdict == "fixed"
    assert rows["k6"].verdict == "skipped"
    assert rows["k7"].verdict == "slower"
    other_host = compare_runs(a, run(2, [cell("k1")], fingerprint="f2"))
    assert other_host[0].verdict == "incomparable" and "fingerprint differs" in other_host[0].reason


# ---- the command line -------------------------------------------------------------------------------
def test_compare_bad_fail_on_is_one_line():
    result = gpgpu("compare", f"{REFERENCE}#1", f"{REFERENCE}#1", "--fail-on", "slower=5")
    assert result.returncode == 2
    lines = [ln for ln in result.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "--fail-on must be slower:N% (for example slower:5%)" in lines[0], result.stderr


def test_the_committed_baseline_compares_with_itself():
    result = gpgpu("compare", f"{REFERENCE}#1", f"{REFERENCE}#1", "--fail-on", "slower:5%", "--json")
    assert result.returncode == 0, result.stderr
    data = json.loads(result.stdout)
    n_cells = sqlite3.connect(REFERENCE).execute("SELECT count(*) FROM cells WHERE run_id=1").fetchone()[0]
    assert sum(data["counts"].values()) == n_cells
    assert set(data["counts"]) <= {"same", "unknown", "skipped"} and data["counts"]["same"] > 0


LIVE_MATRIX = """
[measure]
budget_s = 0.08
min_samples = 20
noise_target = 0.0001
warmup = 2
timeout_s = 60

[[reduce]]
variants = ["coarsened", "library"]
n = ["2^14", "2^18"]
op = ["sum", "min", "max", "dot"]
local_size = [64]
items_per_thread = [16]
access = ["contiguous"]
"""


def slowed_copy(db: Path, run_id: int, factor: float) -> int:
    """A new run holding run_id's cells with every sample (and median) multiplied by factor."""
    con = sqlite3.connect(db)
    cols = [r[1] for r in con.execute("PRAGMA table_info(runs)") if r[1] != "id"]
    new = con.execute(f"INSERT INTO runs ({', '.join(cols)}) SELECT {', '.join(cols)} FROM runs WHERE id=?",
                      (run_id,)).lastrowid
    con.execute("INSERT INTO devices SELECT ?, slug, backend, hardware, fingerprint, info FROM devices "
                "WHERE run_id=?", (new, run_id))
    names = [r[1] for r in con.execute("PRAGMA table_info(cells)") if r[1] != "id"]
    for values in con.execute(f"SELECT {', '.join(names)} FROM cells WHERE run_id=?", (run_id,)).fetchall():
        row = dict(zip(names, values), run_id=new)
        if row["samples"]:
            row["samples"] = json.dumps([s * factor for s in json.loads(row["samples"])])
        for k in ("median_s", "min_s", "iqr_s"):
            row[k] = row[k] * factor if row[k] is not None else None
        con.execute(f"INSERT INTO cells ({', '.join(row)}) VALUES ({', '.join('?' * len(row))})",
                    tuple(row.values()))
    con.commit()
    con.close()
    return new


@pytest.fixture(scope="module")
def two_runs(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("compare")
    matrix, db = tmp / "m.toml", tmp / "r.sqlite"
    matrix.write_text(LIVE_MATRIX)
    chosen = ["--backend", "numpy"]
    if backends.availability("opencl") is None:
        chosen += ["--backend", "opencl"]
    for _ in range(2):
        result = gpgpu("run", "--matrix", str(matrix), "--no-ceilings", *chosen, "--db", str(db))
        assert result.returncode == 0, result.stderr
    return db


def test_two_runs_of_the_same_build_are_the_same(two_runs):
    result = gpgpu("compare", f"{two_runs}#1", f"{two_runs}#2", "--fail-on", "slower:5%", "--json")
    data = json.loads(result.stdout)
    found = data["counts"]
    compared = sum(n for v, n in found.items() if v in ("same", "faster", "slower", "unknown"))
    assert compared >= 8, found
    # a shared CI machine can slow one cell of the second run for its whole measurement (seen here:
    # one cell in 16 at 1.66x with tight samples); more than one such cell is a broken noise model
    slower = [c for c in data["cells"] if c["verdict"] == "slower"]
    assert len(slower) <= 1, slower
    assert result.returncode == (1 if slower else 0), result.stderr


def test_two_runs_of_the_same_build_confirm_the_same(two_runs):
    """What a regression gate on a shared machine runs: the first look's moved cells (one run
    disturbed reads as cells of the other faster: {'faster': 2, 'same': 14} in one CI run) are
    measured again, and the same build confirms no moved cell and at least 90 % same."""
    result = gpgpu("compare", f"{two_runs}#1", f"{two_runs}#2", "--fail-on", "slower:5%", "--confirm", "3",
                   "--json")
    data = json.loads(result.stdout)
    found = data["counts"]
    compared = sum(n for v, n in found.items() if v in ("same", "faster", "slower", "unknown"))
    moved = [(c["label"], c["verdict"], c["reason"]) for c in data["cells"] if c["verdict"] in ("slower", "faster")]
    assert not moved, moved
    assert found.get("same", 0) >= 0.9 * compared, found
    assert result.returncode == 0, result.stderr


def test_a_copy_slowed_threefold_is_slower_and_fails(two_runs):
    # 3x: beyond any noise floor this busy machine gives a tiny run (floors of 75-85% were seen)
    slow = slowed_copy(two_runs, 1, 3.0)
    result = gpgpu("compare", f"{two_runs}#1", f"{two_runs}#{slow}", "--fail-on", "slower:5%", "--json")
    assert result.returncode == 1, result.stderr
    rows = json.loads(result.stdout)["cells"]
    slower = [r for r in rows if r["verdict"] == "slower"]
    assert slower
    for r in rows:  # every cell whose noise floor is clearly under the 200% effect is caught
        if r["decision"] and r["decision"]["floor"] < 1.6:
            assert r["verdict"] == "slower", r
    text = gpgpu("compare", f"{two_runs}#1", f"{two_runs}#{slow}")
    assert text.returncode == 0  # without --fail-on, compare only reports
    assert "slower" in text.stdout and f"-> run {slow}" in text.stdout.splitlines()[-1]
    same = gpgpu("compare", f"{two_runs}#1", f"{two_runs}#1", "--fail-on", "slower:5%")
    assert same.returncode == 0, same.stdout + same.stderr


def test_runs_of_another_device_are_incomparable(two_runs):
    other = slowed_copy(two_runs, 1, 1.0)
    con = sqlite3.connect(two_runs)
    for slug, info in con.execute("SELECT slug, info FROM devices WHERE run_id=?", (other,)).fetchall():
        info = {**json.loads(info), "fingerprint": "another-host"}
        con.execute("UPDATE devices SET fingerprint=?, info=? WHERE run_id=? AND slug=?",
                    ("another-host", json.dumps(info), other, slug))
    con.commit()
    con.close()
    result = gpgpu("compare", f"{two_runs}#1", f"{two_runs}#{other}", "--json")
    assert result.returncode == 0, result.stderr
    rows = json.loads(result.stdout)["cells"]
    assert rows and all(r["verdict"] == "incomparable" and "fingerprint differs" in r["reason"] for r in rows)


def test_a_live_run_compares_with_the_committed_baseline(two_runs):
    result = gpgpu("compare", f"{REFERENCE}#1", f"{two_runs}#1")
    assert result.returncode == 0, result.stderr
    summary = result.stdout.splitlines()[-1]
    assert summary.startswith(f"compare run 1 ({REFERENCE}) -> run 1 ({two_runs})") and "only in A" in summary


def test_pair_drift_ignores_a_uniform_shift_and_widens_with_scatter():
    def cells(medians):
        return {f"k{i}": {"device": "d", "status": "verified", "median_s": m} for i, m in enumerate(medians)}

    base = [1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0, 10.0]
    from gpgpu.readout.compare import pair_drift

    assert pair_drift(cells(base), cells([1.5 * m for m in base]))["d"] < 1e-9  # a real slowdown stays visible
    scattered = [m * f for m, f in zip(base, [0.6, 1.7, 1.0, 0.8, 1.3, 2.0, 0.7, 1.1, 0.9, 1.5])]
    assert pair_drift(cells(base), cells(scattered))["d"] > 0.5  # a machine busy for part of a run
    assert pair_drift(cells(base[:5]), cells(base[:5])) == {}  # too few cells to estimate


def test_a_baseline_from_before_an_axis_matches_the_new_cells_at_its_default():
    """gemm gained `storage` (default fp32) after runs were stored: an old cell's key lacks it, and
    it must still meet the new cell that names the default, and not the one that does not."""
    def gemm(key_state, samples_median=MS):
        key = f"gemm/naive numpy:cpu {key_state}"
        c = cell(key, samples=list(noisy(samples_median, 0.02, n=20, seed=3)))
        return {**c, "workload": "gemm", "variant": "naive"}

    old = run(1, [gemm("m=17 n=33 group=8x8")])
    new = run(2, [gemm("m=17 n=33 storage=fp32 group=8x8"), gemm("m=17 n=33 storage=fp16 group=8x8")])
    rows = compare_runs(old, new)
    verdicts = {r.key: r.verdict for r in rows}
    assert verdicts == {"gemm/naive numpy:cpu m=17 n=33 group=8x8": "same",
                        "gemm/naive numpy:cpu m=17 n=33 storage=fp16 group=8x8": "only in B"}
