"""The run survives what goes wrong inside a cell: build errors, hangs, oversize launches,
interrupts; every measured cell is kept."""

from __future__ import annotations

import shutil
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import pytest

from gpgpu import backends
from gpgpu.harness.results import load, parse_run_ref

ROOT = Path(__file__).resolve().parent.parent
needs_opencl = pytest.mark.skipif(backends.availability("opencl") is not None,
                                  reason=f"OpenCL unavailable: {backends.availability('opencl')}")


def gpgpu(*args, timeout=600):
    return subprocess.run([sys.executable, "-m", "gpgpu", *args], cwd=ROOT, capture_output=True,
                          text=True, timeout=timeout)


def statuses(db: Path) -> dict[str, list[str]]:
    rows = sqlite3.connect(db).execute("SELECT backend, variant, status, reason FROM cells").fetchall()
    out: dict[str, list[str]] = {}
    for backend, variant, status, _ in rows:
        out.setdefault(f"{backend}/{variant}", []).append(status)
    return out


def broken_kernels(tmp_path: Path, edit) -> Path:
    kernels = tmp_path / "kernels"
    shutil.copytree(ROOT / "kernels", kernels)
    path = kernels / "reduce" / "reduce.cl"
    path.write_text(edit(path.read_text()))
    return kernels


@needs_opencl
def test_a_kernel_with_a_syntax_error_fails_its_cells_only(tmp_path):
    kernels = broken_kernels(tmp_path, lambda s: s.replace("const float total = group_reduce",
                                                           "const float total = group_reduce(((", 1))
    db = tmp_path / "r.sqlite"
    result = gpgpu("run", "--quick", "--no-ceilings", "--backend", "opencl", "--backend", "numpy",
                   "--variant", "tree-local", "--variant", "library", "--set", "op=sum",
                   "--db", str(db), "--kernel-dir", str(kernels))
    assert result.returncode == 0, result.stderr
    got = statuses(db)
    assert set(got["opencl/tree-local"]) == {"failed"}
    assert set(got["numpy/library"]) >= {"verified"}
    run = load(parse_run_ref(str(db)))
    failed = [c for c in run["cells"] if c["status"] == "failed"]
    assert all("kernel build failed" in c["reason"] and "reduce.cl" in c["reason"] for c in failed)
    assert all("error" in c["detail"]["error"]["build_log"].lower() for c in failed)
    assert run["status"] == "complete"


TREE_START = "    __local float scratch[LOCAL_SIZE];\n    const size_t base"


def run_with_statement_in_tree(tmp_path: Path, statement: str, *extra: str) -> tuple[Path, dict]:
    """Run tree-local and coarsened sums on OpenCL with `statement` injected at the start of
    reduce_tree (pass 1 of tree-local only); coarsened shows whether the run went on."""
    kernels = broken_kernels(tmp_path, lambda s: s.replace(
        TREE_START, TREE_START.replace("\n", f"\n    {statement}\n", 1), 1))
    db = tmp_path / "r.sqlite"
    result = gpgpu("run", "--quick", "--no-ceilings", "--workload", "reduce", "--backend", "opencl",
                   "--variant", "tree-local", "--variant", "coarsened", "--set", "op=sum", "--set", "n=2^12",
                   "--set", "data=normal", "--set", "host_memory=copy", "--set", "access=strided",
                   "--db", str(db), "--kernel-dir", str(kernels), *extra)
    assert result.returncode == 0, result.stderr
    return db, statuses(db)


@needs_opencl
def test_a_hanging_kernel_times_out_and_the_run_goes_on(tmp_path):
    # spins on a value it never sees: the worker is killed, a fresh one runs on (20 s: the fresh
    # worker's PoCL build of the next cell took over 8 s on a loaded 2-core machine)
    _, got = run_with_statement_in_tree(tmp_path, "while (partials[0] != 12345.0f) partials[1] = 0.0f;",
                                        "--timeout", "20")
    assert got["opencl/tree-local"] == ["timeout"]
    assert "verified" in got["opencl/coarsened"]


@needs_opencl
def test_a_crashing_kernel_marks_its_cell_and_a_fresh_worker_goes_on(tmp_path):
    # a write through a null pointer: PoCL runs kernels in the worker's own threads, so the
    # worker process dies with SIGSEGV mid-cell
    db, got = run_with_statement_in_tree(
        tmp_path, "if (n != 7u) ((__global volatile float*)0)[get_global_id(0)] = 1.0f;")
    assert got["opencl/tree-local"] == ["crashed"]
    assert "verified" in got["opencl/coarsened"]
    reason = sqlite3.connect(db).execute("SELECT reason FROM cells WHERE status='crashed'").fetchone()[0]
    assert "worker process died" in reason


@needs_opencl
def test_oversize_local_size_is_skipped_with_the_limit(tmp_path):
    db = tmp_path / "r.sqlite"
    result = gpgpu("run", "--quick", "--no-ceilings", "--backend", "opencl", "--variant", "tree-local",
                   "--set", "op=sum", "--set", "n=2^12", "--set", "local_size=64,1024",
                   "--db", str(db))
    assert result.returncode == 0, result.stderr
    run = load(parse_run_ref(str(db)))
    by_size = {c["params"]["local_size"]: c for c in run["cells"]}
    assert by_size[64]["status"] == "verified"
    limit = run["devices"][by_size[64]["device"]]["max_work_group_size"]
    if limit < 1024:
        assert by_size[1024]["status"] == "skipped" and "exceeds" in by_size[1024]["reason"]


@needs_opencl
def test_interrupt_keeps_measured_cells_and_resume_finishes(tmp_path):
    db = tmp_path / "r.sqlite"
    args = [sys.executable, "-m", "gpgpu", "run", "--quick", "--no-ceilings", "--backend", "opencl",
            "--variant", "coarsened", "--set", "n=2^12,2^13,2^14", "--db", str(db)]
    proc = subprocess.Popen(args, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 300
    while time.time() < deadline:
        time.sleep(0.5)
        if db.exists() and sqlite3.connect(db).execute("SELECT count(*) FROM cells").fetchone()[0] >= 2:
            break
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert "--resume" in err
    kept = sqlite3.connect(db).execute("SELECT count(*) FROM cells").fetchone()[0]
    assert kept >= 2
    run = load(parse_run_ref(str(db)))
    assert run["status"] == "interrupted"
    resumed = gpgpu("run", "--resume", "--db", str(db))  # the stored plan: nothing else to name
    assert resumed.returncode == 0, resumed.stderr
    final = load(parse_run_ref(str(db)))
    assert final["id"] == run["id"] and final["status"] == "complete"
    keys = [c["key"] for c in final["cells"]]
    # no cell twice; more than were kept unless the interrupt landed after the last cell
    assert len(keys) == len(set(keys)) >= kept
