"""`gpgpu import`: a JSON file written by a real (tiny) pytest-benchmark run of benchmarks/ becomes
a run: cells timed by wall+sync, raw samples when the file has them, extra_info in the columns."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from gpgpu.harness.results import load, parse_run_ref

ROOT = Path(__file__).resolve().parent.parent


def gpgpu(*args, timeout=300):
    return subprocess.run([sys.executable, "-m", "gpgpu", *args], cwd=ROOT, capture_output=True, check=False,
                          text=True, timeout=timeout, env={**os.environ, "COLUMNS": "1000"})


@pytest.fixture(scope="module")
def bench_files(tmp_path_factory):
    """One small benchmark (numpy.sum at 2^22), bounded rounds, written as --benchmark-json and
    saved without its data (--benchmark-save stores only the statistics by default)."""
    tmp = tmp_path_factory.mktemp("bench")
    out = tmp / "out.json"
    result = subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "benchmarks/test_bench_reduce.py",
         "-k", "numpy-library", "--no-ceiling", "--benchmark-json", str(out), "--benchmark-max-time", "0.2",
         "--benchmark-min-rounds", "7", "--benchmark-save", "nodata", "--benchmark-storage", str(tmp / "store")],
        cwd=ROOT, capture_output=True, text=True, timeout=300, check=False)
    assert result.returncode == 0, result.stdout + result.stderr
    saved = next((tmp / "store").rglob("*nodata.json"))
    return out, saved


def test_import_keeps_the_raw_samples_and_maps_extra_info(bench_files, tmp_path):
    out, _ = bench_files
    bench = json.loads(out.read_text())["benchmarks"][0]
    db = tmp_path / "r.sqlite"
    result = gpgpu("import", str(out), "--db", str(db))
    assert result.returncode == 0, result.stderr
    assert "imported 1 benchmarks" in result.stdout
    run = load(parse_run_ref(str(db)))
    assert run["status"] == "complete" and run["provenance"]["imported_from"]["tool"] == "pytest-benchmark"
    [cell] = run["cells"]
    assert cell["key"] == bench["extra_info"]["cell_key"] and cell["device"] == "numpy:cpu"
    assert cell["status"] == "verified" and cell["timer"] == "wall+sync"
    assert cell["samples"] == pytest.approx(bench["stats"]["data"]) and len(cell["samples"]) >= 7
    assert cell["median_s"] == pytest.approx(bench["stats"]["median"])
    assert cell["gbps"] == pytest.approx(bench["extra_info"]["gbps"])
    assert cell["params"] == bench["extra_info"]["params"] and cell["bytes_read"] == 4 * 2**22
    assert cell["detail"]["check"]["ok"] is True and cell["detail"]["check"]["tolerance"] > 0
    assert run["devices"]["numpy:cpu"]["fingerprint"] == bench["extra_info"]["device"]["fingerprint"]
    # an imported run compares with itself like any run
    same = gpgpu("compare", f"{db}#1", f"{db}#1", "--fail-on", "slower:5%")
    assert same.returncode == 0 and "1 same" in same.stdout.splitlines()[-1], same.stdout


def test_import_without_raw_data_keeps_the_statistics(bench_files, tmp_path):
    _, saved = bench_files
    bench = json.loads(saved.read_text())["benchmarks"][0]
    assert "data" not in bench["stats"]
    db = tmp_path / "r.sqlite"
    assert gpgpu("import", str(saved), "--db", str(db)).returncode == 0
    [cell] = load(parse_run_ref(str(db)))["cells"]
    assert cell["samples"] == [] and cell["median_s"] == pytest.approx(bench["stats"]["median"])
    assert cell["n_samples"] == bench["stats"]["rounds"] and cell["iqr_s"] == pytest.approx(bench["stats"]["iqr"])


@pytest.mark.parametrize("content, message", [
    (None, "no pytest-benchmark file at"),
    ("not json", "is not JSON"),
    ('{"rows": []}', "is not a pytest-benchmark file: it needs a 'benchmarks' list"),
    ('{"benchmarks": [{"name": "x", "extra_info": {}, "stats": {"median": 1}}]}', "holds no benchmarks of gpgpu"),
])
def test_bad_import_files_are_one_line(tmp_path, content, message):
    path = tmp_path / "in.json"
    if content is not None:
        path.write_text(content)
    result = gpgpu("import", str(path), "--db", str(tmp_path / "r.sqlite"))
    assert result.returncode == 2
    lines = [ln for ln in result.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and message in lines[0], result.stderr


def test_import_keeps_the_ceilings_the_session_measured(tmp_path):
    """The fraction of ceiling a benchmark reports comes from a ceiling cell the session measured;
    the import stores that cell, so `show` has a ceilings table and `% ceiling` (it printed an
    empty table and blank fractions before)."""
    from gpgpu import backends

    if backends.availability("opencl") is not None:
        pytest.skip(f"the CPU's ceiling is measured through OpenCL: {backends.availability('opencl')}")
    out = tmp_path / "out.json"
    result = subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "benchmarks/test_bench_reduce.py",
         "-k", "numpy-library", "--benchmark-json", str(out), "--benchmark-max-time", "0.2",
         "--benchmark-min-rounds", "5"], cwd=ROOT, capture_output=True, text=True, timeout=600, check=False)
    assert result.returncode == 0, result.stdout + result.stderr
    bench = json.loads(out.read_text())["benchmarks"][0]["extra_info"]
    assert bench["ceiling_cell"]["cell_key"] in bench["ceiling_source"]
    db = tmp_path / "r.sqlite"
    assert gpgpu("import", str(out), "--db", str(db)).returncode == 0
    run = load(parse_run_ref(str(db)))
    ceilings = [c for c in run["cells"] if c["workload"] == "ceiling"]
    assert len(ceilings) == 1 and ceilings[0]["key"] == bench["ceiling_cell"]["cell_key"]
    assert ceilings[0]["status"] == "verified" and ceilings[0]["samples"]
    shown = gpgpu("show", str(db))
    assert shown.returncode == 0, shown.stderr
    ceiling_rows = [line for line in shown.stdout.splitlines() if line.startswith(ceilings[0]["device"])]
    assert any(" read " in line and "GB/s" in line for line in ceiling_rows), shown.stdout
    numpy_row = next(line for line in shown.stdout.splitlines() if line.startswith("numpy:cpu") and "library" in line)
    assert "%" in numpy_row, numpy_row  # the fraction of the CPU's read roof
