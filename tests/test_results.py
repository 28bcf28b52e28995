import sqlite3

import pytest

from gpgpu.errors import GpgpuError
from gpgpu.harness.results import SCHEMA_VERSION, Results, load, parse_run_ref
from gpgpu.workloads.spec import Cell, Traffic

CELL = Cell("reduce", "tree-local", "opencl:x:y", (("n", 1024), ("op", "sum")))
VERIFIED = {"status": "verified", "reason": "", "timer": "t", "samples": [1e-3, 2e-3, 3e-3],
            "stats": {"median": 2e-3, "min": 1e-3, "iqr": 1e-3, "rel_noise": 0.5, "n": 3},
            "check": {"ok": True}}


def test_cells_are_committed_with_samples_and_traffic(tmp_path):
    db = tmp_path / "r.sqlite"
    results = Results(db)
    run = results.start_run("gpgpu run", 7, {"m": 1}, {"host": "h"})
    results.add_device(run, {"slug": "opencl:x:y", "backend": "opencl", "hardware": "cpu:h",
                             "fingerprint": "f", "name": "dev"})
    results.add_cell(run, CELL, VERIFIED, Traffic(4096, 4, 1024))
    # a second connection sees the row before the run finishes: nothing waits for the end
    rows = sqlite3.connect(db).execute("SELECT status, samples, gbps FROM cells").fetchall()
    assert rows[0][0] == "verified" and rows[0][1] == "[0.001, 0.002, 0.003]"
    assert abs(rows[0][2] - 4100 / 2e-3 / 1e9) < 1e-12
    results.finish_run(run, "complete")
    loaded = load(parse_run_ref(f"{db}#{run}"))
    assert loaded["status"] == "complete" and loaded["seed"] == 7
    assert loaded["cells"][0]["params"] == {"n": 1024, "op": "sum"}
    assert loaded["devices"]["opencl:x:y"]["name"] == "dev"
    assert results.done_keys(run) == {CELL.key()}


def test_schema_version_is_checked(tmp_path):
    db = tmp_path / "r.sqlite"
    Results(db).close()
    con = sqlite3.connect(db)
    con.execute("UPDATE meta SET value='999' WHERE key='schema_version'")
    con.commit()
    with pytest.raises(GpgpuError, match=f"reads {SCHEMA_VERSION}"):
        Results(db)


@pytest.mark.parametrize("text", ["lastest", "run.txt", "r.sqlite#x"])
def test_bad_run_references(text):
    with pytest.raises(GpgpuError):
        parse_run_ref(text)


def test_missing_run_names_the_valid_ones(tmp_path):
    results = Results(tmp_path / "r.sqlite")
    run = results.start_run("c", 1, {}, {})
    with pytest.raises(GpgpuError, match=f"runs: {run}"):
        results.run(run + 5)


def test_a_cell_that_failed_after_timing_keeps_no_performance_figure(tmp_path):
    results = Results(tmp_path / "r.sqlite")
    run = results.start_run("c", 1, {}, {})
    failed = {**VERIFIED, "status": "failed", "reason": "verification failed after timing: drift"}
    results.add_cell(run, CELL, failed, None)
    row = sqlite3.connect(tmp_path / "r.sqlite").execute(
        "SELECT median_s, gbps, own_gbps, samples, reason FROM cells").fetchone()
    assert row[:4] == (None, None, None, None) and "drift" in row[4]


def test_a_workload_unit_of_work_is_stored_and_printed_per_second():
    """nbody counts interactions (n^2 a step): the cells table prints them per second beside
    GFLOP/s, scaled to a readable prefix; a cell without a unit of its own prints nothing more."""
    from gpgpu.readout.tables import work_rate
    from gpgpu.workloads import get

    spec = get("nbody")
    cell = Cell("nbody", "naive", "opencl:x:cpu", (("n", 4096),))
    assert spec.work(cell).count == 4096 ** 2 and spec.work(cell).unit == "interactions"
    stored = {"median_s": 4096 ** 2 / 3.54e9, "detail": {"work": {"count": 4096 ** 2, "unit": "interactions"}}}
    assert work_rate(stored) == " (3.54 G interactions/s)"
    assert work_rate({"median_s": 1e-3, "detail": {}}) == ""
    assert get("reduce").work(Cell("reduce", "coarsened", "opencl:x:cpu", (("n", 8),))) is None


def test_retry_forgets_only_the_skips_for_a_missing_package(tmp_path):
    """A cell skipped because a package was missing is measured again by --resume --retry (the box
    installs warp after the CuPy cells that run its scripts); a skip the variant itself causes stays."""
    from gpgpu.errors import missing_package

    results = Results(tmp_path / "r.sqlite")
    run = results.start_run("c", 1, {}, {})
    other = Cell("reduce", "tree-local", "opencl:x:y", (("n", 2048), ("op", "sum")))
    results.add_cell(run, CELL, {"status": "skipped", "reason": missing_package("warp-lang", ": a script")}, None)
    results.add_cell(run, other, {"status": "skipped", "reason": "local_size=2048 exceeds the limit"}, None)
    assert results.forget_missing_package_skips(run) == 1
    rows = sqlite3.connect(tmp_path / "r.sqlite").execute("SELECT key, reason FROM cells").fetchall()
    assert rows == [(other.key(), "local_size=2048 exceeds the limit")]
