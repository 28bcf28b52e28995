"""`gpgpu memory`: the transfer matrix printed from a run's cells (a figure above its cap or a
strategy that moves nothing reads "zero-copy", never a bandwidth), measured end to end on the CPU
devices and read back with --show; and the report's transfer charts from the same run."""

from __future__ import annotations

import subprocess
import sys

import pytest

from gpgpu.commands import memory

TINY = """
[measure]
budget_s = 0.01
min_samples = 2
warmup = 0

[[transfer]]
variants = ["bandwidth"]
bytes = ["2^12", "2^20"]
direction = ["upload", "download"]
strategy = ["pageable", "zero-copy"]

[[transfer]]
variants = ["library"]
bytes = ["2^12", "2^20"]

[[memspace]]
variants = ["global-coalesced"]
n = ["2^16"]
"""


def point(nbytes, gbps, zero_copy=False, moves_data=True):
    return {"bytes": nbytes, "payload_gbps": gbps, "zero_copy": zero_copy, "moves_data": moves_data}


def test_matrix_rows_say_zero_copy_where_no_data_moved():
    curves = {"dev": {"lines": [
        {"variant": "bandwidth", "strategy": "pageable", "direction": "upload", "blocking": "yes",
         "points": [point(4096, 0.5), point(2**20, 12.0)]},
        {"variant": "bandwidth", "strategy": "zero-copy", "direction": "upload", "blocking": "yes",
         "points": [point(4096, 0.4, moves_data=False), point(2**20, 900.0, zero_copy=True)]}],
        "overlap": [], "unified": []}}
    head, rows = memory.matrix_rows(curves)
    assert head[-2:] == ["4 KiB", "1 MiB"]
    assert rows[0][-2:] == ["0.5", "12"]
    assert rows[1][-2:] == ["zero-copy", "zero-copy"]


def run_cli(*args):
    return subprocess.run([sys.executable, "-m", "gpgpu", "memory", *args], capture_output=True, text=True,
                          timeout=600)


@pytest.fixture(scope="module")
def measured(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("memory")
    matrix = tmp / "tiny.toml"
    matrix.write_text(TINY)
    db = tmp / "m.sqlite"
    done = run_cli("--matrix", str(matrix), "--backend", "opencl", "--backend", "numpy", "--no-ceilings",
                   "--db", str(db))
    return done, db


def test_memory_measures_and_prints_the_transfer_matrix(measured):
    done, db = measured
    if "opencl" not in done.stdout:
        pytest.skip(f"no OpenCL device here: {done.stderr.strip()[-300:]}")
    assert done.returncode == 0, done.stderr[-2000:]
    table = done.stdout.split("transfer matrix")[1]
    rows = [line.split() for line in table.splitlines() if line.startswith("opencl:")]
    pageable = [r for r in rows if r[2] == "pageable"]
    assert {r[3] for r in pageable} == {"upload", "download"}
    assert all(float(v) > 0 for r in pageable for v in r[-2:])
    assert any(line.startswith("numpy:") for line in table.splitlines())
    shown = run_cli("--show", f"{db}#1")
    assert shown.returncode == 0 and shown.stdout.split("transfer matrix")[1] == table


def test_the_report_draws_the_transfer_curves(measured):
    done, db = measured
    if "opencl" not in done.stdout:
        pytest.skip(f"no OpenCL device here: {done.stderr.strip()[-300:]}")
    from gpgpu.harness import results
    from gpgpu.readout.report import data, plots

    run = results.load(results.parse_run_ref(f"{db}#1"))
    charts = [plot for workload, plot in data.curve_plots(run) if workload == "transfer"]
    if not charts:
        pytest.skip("no verified transfer cells (no OpenCL device here)")
    titles = {c.title for c in charts}
    assert "Transfers: upload on numpy:cpu" in titles
    upload = next(c for c in charts if c.title.startswith("Transfers: upload on opencl"))
    labels = [label for label, _, _ in upload.lines]
    assert "pageable" in labels and "cap" in labels and "zero-copy" not in labels
    assert plots.lines_png(upload).startswith(b"\x89PNG")
