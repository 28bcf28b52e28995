"""`gpgpu verify`: correctness only, a fresh seed each time (printed, reproducible with --seed),
per-device counts, every failure listed, non-zero exit on any failure. (tests/test_verify.py
holds the tolerance tests of the reduce check.)"""

from __future__ import annotations

import re
import shutil
import sqlite3
import subprocess
import sys
from pathlib import Path

import pytest

from gpgpu import backends
from conftest import first_kernel_backend

ROOT = Path(__file__).resolve().parent.parent
needs_opencl = pytest.mark.skipif(backends.availability("opencl") is not None,
                                  reason=f"OpenCL unavailable: {backends.availability('opencl')}")
SMALL = ["--quick", "--workload", "reduce", "--set", "op=sum", "--set", "n=2^12", "--set", "host_memory=copy"]


def gpgpu(*args, timeout=300):
    return subprocess.run([sys.executable, "-m", "gpgpu", *args], cwd=ROOT, capture_output=True, check=False,
                          text=True, timeout=timeout)


def printed_seed(stdout: str) -> int:
    first = stdout.splitlines()[0]
    match = re.fullmatch(r"verify: seed (\d+) \(reproduce with --seed \1\)", first)
    assert match, stdout
    return int(match.group(1))


def test_verify_passes_with_a_fresh_printed_seed_and_counts_per_device(tmp_path):
    db = tmp_path / "v.sqlite"
    result = gpgpu("verify", *SMALL, "--backend", "numpy", "--backend", first_kernel_backend(), "--variant", "library",
                   "--variant", "coarsened", "--db", str(db))
    assert result.returncode == 0, result.stdout + result.stderr
    seed = printed_seed(result.stdout)
    assert sqlite3.connect(db).execute("SELECT seed FROM runs").fetchone()[0] == seed
    lines = result.stdout.splitlines()
    numpy_row = next(ln.split() for ln in lines if ln.startswith("numpy:cpu"))
    assert int(numpy_row[1]) >= 1 and numpy_row[2] == "0"  # verified, failed
    assert lines[-1].startswith("verify ok: ") and f"seed {seed}" in lines[-1]
    # one launch per cell: correctness, not timing
    assert {n for (n,) in sqlite3.connect(db).execute("SELECT n_samples FROM cells WHERE status='verified'")} == {1}
    again = gpgpu("verify", *SMALL, "--backend", "numpy", "--variant", "library")
    assert again.returncode == 0 and printed_seed(again.stdout) != seed


@needs_opencl
def test_an_injected_wrong_result_fails_verify_and_names_the_cell(tmp_path):
    kernels = tmp_path / "kernels"
    shutil.copytree(ROOT / "kernels", kernels)
    source = kernels / "reduce" / "reduce.cl"
    text = source.read_text()
    assert "partials[get_group_id(0)] = total;" in text
    source.write_text(text.replace("partials[get_group_id(0)] = total;",
                                   "partials[get_group_id(0)] = total + 1.0f;", 1))  # pass 1 of tree-local
    result = gpgpu("verify", *SMALL, "--backend", "opencl", "--variant", "tree-local", "--variant", "coarsened",
                   "--seed", "77", "--kernel-dir", str(kernels))
    assert result.returncode == 1, result.stdout + result.stderr
    assert printed_seed(result.stdout) == 77
    failures = [ln for ln in result.stdout.splitlines() if ln.startswith("  reduce/")]
    assert failures and all("reduce/tree-local" in ln and "verification failed" in ln for ln in failures)
    row = next(ln.split() for ln in result.stdout.splitlines() if ln.startswith("opencl:"))
    assert int(row[1]) >= 1 and int(row[2]) == len(failures)  # coarsened verified, tree-local failed
    assert result.stdout.splitlines()[-1].startswith("verify FAILED: ")


def test_verify_bad_input_is_one_line():
    result = gpgpu("verify", "--workload", "reduse")
    assert result.returncode == 2
    lines = [ln for ln in result.stderr.splitlines() if ln.strip()]
    # the workloads a fresh process knows (this one may hold a plugin's that another test registered)
    valid = subprocess.run([sys.executable, "-c", "from gpgpu import workloads; print(', '.join(workloads.names()))"],
                           capture_output=True, text=True, check=True).stdout.strip()
    assert "reduce" in valid
    assert len(lines) == 1 and f"unknown workload 'reduse'; valid: {valid}" in lines[0], result.stderr
