"""Hostile input and faults, as a user who tries to break the harness would meet them: each gives
one line (`gpgpu: error: ...`) naming what was wrong and what is valid, exits 2, and loses no cell
already committed. Runs use the null backend of tests/null_plugin.py where no GPU API matters.

Matrix keys and types, run references and `latest`, resume contradictions, database faults (a
truncated file, a file of another kind, a read-only place, a disk that fills mid-run: simulated
with sqlite3.OperationalError, since a tiny filesystem needs root to mount), bad sigma and
unverified pictures for `gpgpu blur`, odd sizes, backends named but unavailable, and the read-out
slips a new user hit (CSV formatting, provenance package versions)."""

from __future__ import annotations

import csv
import io
import json
import os
import sqlite3
import stat
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from gpgpu import backends
from gpgpu.harness import results as results_mod

ROOT = Path(__file__).resolve().parent.parent
HERE = Path(__file__).resolve().parent
IS_ROOT = hasattr(os, "geteuid") and os.geteuid() == 0

NULL_MATRIX = """
[measure]
budget_s = 0.005
min_samples = 3
warmup = 0
end_to_end_budget_s = 0.0

[[faults]]
variants = ["ok"]
n = [10, 20, 30, 40, 50, 60]
"""


def env() -> dict[str, str]:
    return {**os.environ, "GPGPU_PLUGINS": "null_plugin",
            "PYTHONPATH": os.pathsep.join(filter(None, [str(HERE), os.environ.get("PYTHONPATH")]))}


def gpgpu(*args: str, timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "gpgpu", *args], cwd=ROOT, env=env(), capture_output=True,
                          text=True, timeout=timeout)


def one_line_error(result: subprocess.CompletedProcess, *needles: str) -> str:
    """The command failed with one error line on stderr (the progress lines of cells measured
    before it aside) and no traceback, naming every needle; returns the line."""
    assert result.returncode == 2, (result.returncode, result.stderr)
    lines = [line for line in result.stderr.splitlines() if line.strip() and not line.startswith("[")]
    assert len(lines) == 1 and lines[0].startswith("gpgpu: error: "), result.stderr
    assert "Traceback" not in result.stderr + result.stdout
    for needle in needles:
        assert needle in lines[0], (needle, lines[0])
    return lines[0]


def committed(db: Path) -> list[tuple]:
    with sqlite3.connect(db) as con:
        return con.execute("SELECT run_id, key, status, median_s FROM cells ORDER BY id").fetchall()


@pytest.fixture()
def null_db(tmp_path) -> Path:
    """A database holding one complete null-backend run of six cells."""
    matrix, db = tmp_path / "null.toml", tmp_path / "r.sqlite"
    matrix.write_text(NULL_MATRIX)
    made = gpgpu("run", "--matrix", str(matrix), "--backend", "null", "--db", str(db))
    assert made.returncode == 0, made.stderr
    assert len(committed(db)) == 6
    return db


# ---- matrix files: keys and types, before the first cell -----------------------------------------
BAD_MATRICES = [
    ('[measure]\nbudget_s = "fast"\n', ("budget_s", "'fast'", "takes")),
    ('[measure]\nmin_samples = "x"\n', ("min_samples", "'x'")),
    ("[measure]\nnoise_target = [1]\n", ("noise_target", "[1]")),
    ("[measure]\ntimeout_s = -1\n", ("timeout_s", "-1", "out of range")),
    ("[measure]\nbudget_s = -5\n", ("budget_s", "-5")),
    ("[measure]\nbudgt_s = 1\n", ("budgt_s", "valid:", "budget_s")),
    ('[[faults]]\nvariants = "ok"\n', ("variants", "'ok'", "must be a list")),
    ("[[faults]]\nskip = 3\n", ("skip = 3", "string saying why")),
    ("[[faults]]\nn = []\n", ("axis n", "empty list")),
    ("[[faults]]\nn = [0]\n", ("n", "0")),
    ('[[faults]]\nn = ["many"]\n', ("n", "many")),
    ("[[faults]]\nsize = [3]\n", ("unknown key 'size'", "valid:", "n")),
    ("[[nosuch]]\nn = [1]\n", ("nosuch", "faults")),
    ("[[faults]\nn = [1]\n", ("not valid TOML",)),
]


@pytest.mark.parametrize("text, needles", BAD_MATRICES, ids=[t.splitlines()[-1][:24] for t, _ in BAD_MATRICES])
def test_a_bad_matrix_file_is_one_line_before_any_cell(null_db, tmp_path, text, needles):
    before = committed(null_db)
    matrix = tmp_path / "bad.toml"
    matrix.write_text(text)
    result = gpgpu("run", "--matrix", str(matrix), "--backend", "null", "--db", str(null_db))
    one_line_error(result, *needles)
    assert committed(null_db) == before  # no new run, no cell touched


@pytest.mark.parametrize("args, needles", [
    (["--timeout", "-1"], ("--timeout", "-1")),
    (["--budget", "-1"], ("--budget", "-1")),
    (["--set", "n=0"], ("n", "0")),
    (["--set", "colour=red"], ("colour", "valid")),
    (["--variant", "teleport"], ("teleport", "valid")),
    (["--retry"], ("--retry", "--resume")),
])
def test_bad_run_arguments_are_one_line(null_db, tmp_path, args, needles):
    before = committed(null_db)
    matrix = tmp_path / "null.toml"
    matrix.write_text(NULL_MATRIX)
    one_line_error(gpgpu("run", "--matrix", str(matrix), "--backend", "null", "--db", str(null_db), *args), *needles)
    assert committed(null_db) == before


# ---- resume ----------------------------------------------------------------------------------------
@pytest.mark.parametrize("args, flag", [(["--quick"], "--quick"), (["--workload", "reduce"], "--workload"),
                                        (["--set", "n=5"], "--set"), (["--seed", "3"], "--seed")])
def test_resume_refuses_arguments_that_contradict_the_stored_run(null_db, args, flag):
    before = committed(null_db)
    one_line_error(gpgpu("run", "--resume", "--db", str(null_db), *args), flag, "contradict")
    assert committed(null_db) == before


def test_retry_measures_the_timed_out_cells_again(tmp_path):
    matrix, db = tmp_path / "slow.toml", tmp_path / "r.sqlite"
    matrix.write_text(NULL_MATRIX.replace('variants = ["ok"]\nn = [10, 20, 30, 40, 50, 60]',
                                          'variants = ["ok", "slow"]\nn = [10]\ndelay_ms = [1500]'))
    first = gpgpu("run", "--matrix", str(matrix), "--backend", "null", "--db", str(db), "--timeout", "1")
    assert first.returncode == 0, first.stderr
    assert sorted(s for _, _, s, _ in committed(db)) == ["timeout", "verified"]
    again = gpgpu("run", "--resume", "--retry", "--db", str(db), "--timeout", "60")
    assert again.returncode == 0, again.stderr
    cells = committed(db)
    assert sorted(s for _, _, s, _ in cells) == ["verified", "verified"] and {r for r, *_ in cells} == {1}


# ---- run references and `latest` --------------------------------------------------------------------
@pytest.mark.parametrize("ref, needles", [("latest:imports", ("imports", "valid: run, import, verify")),
                                          ("results.txt", ("RUN must be", "latest:KIND")),
                                          ("r.sqlite#x", ("'#'", "'x'"))])
def test_bad_run_references_are_one_line(null_db, ref, needles):
    one_line_error(gpgpu("show", ref, "--db", str(null_db)), *needles)


def test_latest_says_which_run_it_picked_and_takes_a_kind(null_db):
    shown = gpgpu("show", "latest", "--db", str(null_db))
    assert shown.returncode == 0 and f"gpgpu: latest is run 1 of {null_db} (gpgpu run --matrix" in shown.stderr
    kind = gpgpu("show", "latest:run", "--db", str(null_db))
    assert kind.returncode == 0 and "latest:run is run 1" in kind.stderr
    one_line_error(gpgpu("show", "latest:import", "--db", str(null_db)), "no run made by `gpgpu import`",
                   "1 (run)")


# ---- database faults --------------------------------------------------------------------------------
def test_a_truncated_database_is_one_line_and_the_copy_kept(null_db):
    data = null_db.read_bytes()
    null_db.write_bytes(data[: len(data) // 3])
    for args in (["show", "--db", str(null_db)], ["run", "--quick", "--backend", "null", "--db", str(null_db)]):
        one_line_error(gpgpu(*args), str(null_db))
    assert null_db.stat().st_size == len(data) // 3  # nothing rewrote the damaged file


def test_a_file_of_another_kind_is_one_line(tmp_path):
    other = tmp_path / "notes.sqlite"
    other.write_text("these are my notes, not a database\n" * 100)
    for args in (["show", "--db", str(other)], ["run", "--quick", "--backend", "null", "--db", str(other)]):
        one_line_error(gpgpu(*args), str(other), "not a readable results database", "--db")
    assert other.read_text().startswith("these are my notes")


def test_an_empty_sqlite_file_of_another_program_is_named(tmp_path):
    other = tmp_path / "other.sqlite"
    with sqlite3.connect(other) as con:
        con.execute("CREATE TABLE recipes (name TEXT)")
    one_line_error(gpgpu("show", "--db", str(other)), "no results (no schema version)")


def test_a_place_that_cannot_be_written_is_one_line(tmp_path):
    if IS_ROOT:  # root writes through permission bits: use a file system that is read-only for all
        place = Path("/proc/gpgpu-results/r.sqlite")
    else:
        locked = tmp_path / "locked"
        locked.mkdir()
        locked.chmod(stat.S_IRUSR | stat.S_IXUSR)
        place = locked / "sub" / "r.sqlite"
    one_line_error(gpgpu("run", "--quick", "--backend", "null", "--db", str(place)), str(place), "--db")


@pytest.mark.skipif(IS_ROOT, reason="root writes a read-only file anyway: no read-only file to test as root")
def test_a_read_only_database_reads_but_does_not_run(null_db):
    before = committed(null_db)
    null_db.chmod(stat.S_IRUSR)
    try:
        assert gpgpu("show", "--db", str(null_db)).returncode == 0
        one_line_error(gpgpu("run", "--quick", "--backend", "null", "--db", str(null_db)), "cannot be written")
    finally:
        null_db.chmod(stat.S_IRUSR | stat.S_IWUSR)
    assert committed(null_db) == before


FULL_DISK_RUN = """
import sqlite3, sys
from gpgpu import cli
from gpgpu.harness import results


class FullDisk:
    # a sqlite3 connection whose writes fail as a full disk's do; reads pass through
    def __init__(self, real):
        self.real = real

    def execute(self, sql, params=()):
        if sql.lstrip().upper().startswith(("INSERT", "UPDATE", "DELETE")):
            raise sqlite3.OperationalError("database or disk is full")
        return self.real.execute(sql, params)

    def __getattr__(self, name):
        return getattr(self.real, name)


real_add = results.Results.add_cell


def add_cell(self, *args, **kwargs):  # the disk fills after three cells
    if self.db.execute("SELECT count(*) FROM cells").fetchone()[0] >= 3 and not isinstance(self.db, FullDisk):
        self.db = FullDisk(self.db)
    return real_add(self, *args, **kwargs)


if __name__ == "__main__":  # the harness's workers import this file again (spawn)
    results.Results.add_cell = add_cell
    sys.exit(cli.main(sys.argv[1:]))
"""


def test_a_disk_that_fills_mid_run_keeps_every_committed_cell_and_resumes(tmp_path):
    matrix, db, script = tmp_path / "null.toml", tmp_path / "r.sqlite", tmp_path / "full_disk.py"
    matrix.write_text(NULL_MATRIX)
    script.write_text(FULL_DISK_RUN)
    full = subprocess.run([sys.executable, str(script), "run", "--matrix", str(matrix), "--backend", "null",
                           "--db", str(db)], cwd=ROOT, env=env(), capture_output=True, text=True, timeout=300)
    line = one_line_error(full, str(db), "is full", "every cell committed before is kept", "--resume")
    kept = committed(db)
    assert len(kept) == 3 and all(status == "verified" for _, _, status, _ in kept), line
    resumed = gpgpu("run", "--resume", "--db", str(db))  # space freed
    assert resumed.returncode == 0, resumed.stderr
    final = committed(db)
    assert len(final) == 6 and final[:3] == kept  # the first three untouched, the rest measured


# ---- gpgpu blur ---------------------------------------------------------------------------------------
@pytest.fixture()
def small_png(tmp_path) -> Path:
    from gpgpu.workloads import imageio

    path = tmp_path / "in.png"
    rng = np.random.default_rng(0)
    imageio.write(path, imageio.Picture(rng.integers(0, 256, (24, 31, 3)).astype(np.uint8), ["R", "G", "B"],
                                        "uint8", -1))
    return path


@pytest.mark.parametrize("sigma", ["inf", "nan", "-1", "0", "11"])
def test_blur_sigma_out_of_range_is_one_line(small_png, tmp_path, sigma):
    out = tmp_path / "out.png"
    blur = gpgpu("blur", str(small_png), str(out), "--sigma", sigma, "--backend", "numpy", "--variant", "library")
    one_line_error(blur, "--sigma")
    assert not out.exists()


def test_an_unverified_blur_writes_nothing_unless_asked(small_png, tmp_path, monkeypatch, capsys):
    """A wrong result is never left where the user asked for a picture: exit 1 and no file, or
    the file with --keep-unverified (still exit 1)."""
    from gpgpu import cli, workloads
    from gpgpu.workloads.spec import Check

    blur = workloads.get("blur")
    monkeypatch.setattr(type(blur), "check_in_strips",
                        lambda self, cell, image, weights, got: Check(False, 0.07, 0.07, 1e-5, "planted error"))
    out = tmp_path / "out.png"
    numpy = ["--backend", "numpy", "--variant", "library"]
    assert cli.main(["blur", str(small_png), str(out), "--sigma", "1", *numpy]) == 1
    assert not out.exists() and "FAILED" in capsys.readouterr().err
    assert cli.main(["blur", str(small_png), str(out), "--sigma", "1", *numpy, "--keep-unverified"]) == 1
    assert out.exists()


def test_blur_reports_integer_pictures_in_steps_of_the_stored_integer(small_png, tmp_path):
    result = gpgpu("blur", str(small_png), str(tmp_path / "o.png"), "--sigma", "1.5", "--backend", "numpy",
                   "--variant", "library")
    assert result.returncode == 0, result.stderr
    assert "LSB" in result.stdout and "uint8" in result.stdout, result.stdout


# ---- sizes that are not powers of two -------------------------------------------------------------------
@pytest.mark.parametrize("n, op", [(1, "min"), (1, "sum"), (3, "max"), (1031, "sum"), (1031, "dot")])
def test_vector_variants_take_any_length(n, op):
    """vec4 and private dropped the n % 4 tail (n = 1031 gave a wrong sum, n = 1 a min of inf);
    Warp raised a reshape error."""
    from gpgpu.harness.measure import MeasureConfig, measure
    from gpgpu.workloads import get
    from gpgpu.workloads.spec import Cell

    spec = get("reduce")
    once = MeasureConfig(warmup=0, min_samples=1, max_samples=1, budget_s=0.0, end_to_end_budget_s=0.0)
    ran = 0
    for backend in ("opencl", "glsl", "warp"):
        if backends.availability(backend) is not None:
            continue
        device = backends.module(backend).open_devices()[0]
        for variant in ("vec4", "private"):
            params = {a: spec.axes[a].default[0] for a in spec.variant_axes(variant)}
            params.update(n=n, op=op, local_size=64, items_per_thread=4)
            cell = Cell("reduce", variant, device.info.slug, tuple(params.items()))
            inputs = spec.make_inputs(cell.p, np.random.default_rng(n))
            record = measure(cell, spec, device, inputs, spec.reference(cell.p, inputs), once)
            assert record["status"] == "verified", f"{cell.key()}: {record.get('reason')}"
            ran += 1
    if not ran:
        pytest.skip("no kernel backend is available here")


# ---- weak messages ------------------------------------------------------------------------------------
def test_an_unavailable_backend_named_says_why():
    missing = next((b for b in backends.BACKENDS if backends.availability(b)), None)
    if missing is None:
        pytest.skip("every backend is available here: none to name as missing")
    one_line_error(gpgpu("run", "--quick", "--backend", missing, "--db", os.devnull + ".sqlite"),
                   f"backend {missing} is unavailable here:", backends.availability(missing)[:30])


# ---- read-out slips ----------------------------------------------------------------------------------
def test_csv_writes_sizes_as_the_tables_do_with_the_number_beside(tmp_path):
    from gpgpu.commands.export import to_csv

    run = {"provenance": {}, "devices": {}, "cells": [
        {"id": 1, "run_id": 1, "key": "k", "workload": "reduce", "variant": "vec4", "device": "d",
         "status": "verified", "params": {"n": 2**29, "op": "sum", "local_size": 64}, "samples": [1e-3]}]}
    [row] = list(csv.DictReader(io.StringIO(to_csv(run))))
    assert row["param.n"] == "2^29" and row["param.n.value"] == str(2**29)
    assert row["param.local_size"] == "64" and "param.local_size.value" not in row  # no second column needed


def test_provenance_names_the_packages_behind_every_backend():
    from gpgpu.harness.provenance import PACKAGES, package_versions

    for name in ("scipy", "OpenImageIO", "matplotlib", "opencv-python-headless", "numpy"):
        assert name in PACKAGES
    found = package_versions()
    assert found["numpy"] == np.__version__


def test_a_run_stores_its_package_versions_and_code(null_db):
    run = results_mod.load(results_mod.parse_run_ref(str(null_db)))
    prov = run["provenance"]
    assert prov["packages"]["numpy"] == np.__version__
    assert len(prov["code"]["fingerprint"]) == 16 and json.dumps(prov["commit"])
