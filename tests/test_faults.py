"""The runner's fault handling on the null backend (tests/null_plugin.py), which needs no GPU API:
a crash, a hang, a failed check and a setup error each mark their own cell and the run goes on;
an interrupted run keeps its cells and a bare --resume finishes exactly its stored plan."""

from __future__ import annotations

import os
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
HERE = Path(__file__).resolve().parent

FAULT_MATRIX = """
[measure]
budget_s = 0.01
min_samples = 3
warmup = 0
end_to_end_budget_s = 0.0

[[faults]]
variants = ["ok", "wrong", "raise", "crash", "hang"]
n = [100, 1000]
"""

SLOW_MATRIX = """
[measure]
budget_s = 0.01
min_samples = 3
max_samples = 3
warmup = 0

[[faults]]
variants = ["slow"]
n = [10, 20, 30, 40, 50, 60, 70, 80]
delay_ms = [60]
"""


def env() -> dict[str, str]:
    return {**os.environ, "GPGPU_PLUGINS": "null_plugin",
            "PYTHONPATH": os.pathsep.join(filter(None, [str(HERE), os.environ.get("PYTHONPATH")]))}


def gpgpu(*args: str, timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "gpgpu", *args], cwd=ROOT, env=env(), capture_output=True,
                          text=True, timeout=timeout)


def cells(db: Path) -> list[tuple[str, str, str]]:
    with sqlite3.connect(db) as con:
        return con.execute("SELECT variant, status, reason FROM cells ORDER BY id").fetchall()


def test_each_fault_marks_only_its_own_cell(tmp_path):
    matrix, db = tmp_path / "faults.toml", tmp_path / "r.sqlite"
    matrix.write_text(FAULT_MATRIX)
    result = gpgpu("run", "--matrix", str(matrix), "--backend", "null", "--db", str(db), "--timeout", "4")
    assert result.returncode == 0, result.stderr
    by_variant: dict[str, set[str]] = {}
    for variant, status, reason in cells(db):
        by_variant.setdefault(variant, set()).add(status)
        assert status == "verified" or reason, f"{variant} {status} without a reason"
    assert by_variant == {"ok": {"verified"}, "wrong": {"failed"}, "raise": {"failed"},
                          "crash": {"crashed"}, "hang": {"timeout"}}
    reasons = {v: r for v, _, r in cells(db)}
    assert "setup failed on purpose" in reasons["raise"] and "exit code 77" in reasons["crash"]
    assert "verification failed before timing" in reasons["wrong"]
    with sqlite3.connect(db) as con:
        assert con.execute("SELECT status FROM runs").fetchone()[0] == "complete"


def test_an_interrupted_run_resumes_its_own_plan(tmp_path):
    matrix, db = tmp_path / "slow.toml", tmp_path / "r.sqlite"
    matrix.write_text(SLOW_MATRIX)
    proc = subprocess.Popen([sys.executable, "-m", "gpgpu", "run", "--matrix", str(matrix), "--backend", "null",
                             "--db", str(db)], cwd=ROOT, env=env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    deadline = time.time() + 120
    while time.time() < deadline and (not db.exists() or len(cells(db)) < 2):
        time.sleep(0.2)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130 and "--resume" in err
    kept = cells(db)
    assert 2 <= len(kept) < 8 and all(status == "verified" for _, status, _ in kept)
    # a bare resume: no matrix named, so the default preset would be wrong; the stored plan rules
    result = gpgpu("run", "--resume", "--db", str(db))
    assert result.returncode == 0, result.stderr
    final = cells(db)
    assert len(final) == 8 and {v for v, _, _ in final} == {"slow"}
    assert all(status == "verified" for _, status, _ in final)
    with sqlite3.connect(db) as con:
        assert con.execute("SELECT count(*), max(status) FROM runs").fetchone() == (1, "complete")


def test_a_context_losing_error_fails_its_cell_only_and_the_next_cell_gets_a_fresh_worker(tmp_path):
    """On the H100 one Warp cell's CUDA error 700 (illegal address) failed the next 33 Warp cells
    of the run with "Failed to allocate": a sticky error outlives its cell in that process."""
    matrix, db = tmp_path / "poison.toml", tmp_path / "r.sqlite"
    matrix.write_text(FAULT_MATRIX.replace('["ok", "wrong", "raise", "crash", "hang"]', '["poison", "ok"]'))
    result = gpgpu("run", "--matrix", str(matrix), "--backend", "null", "--db", str(db), "--timeout", "20")
    assert result.returncode == 0, result.stderr
    statuses = [(variant, status) for variant, status, _ in cells(db)]
    assert statuses == [("poison", "failed"), ("ok", "verified"), ("poison", "failed"), ("ok", "verified")]
    reasons = [reason for variant, _, reason in cells(db) if variant == "poison"]
    assert all("on purpose" in r and "poisoned" in r for r in reasons)


def test_warp_names_cudas_sticky_errors_as_context_losing():
    from gpgpu.backends.warp import WarpDevice

    cuda = object.__new__(WarpDevice)
    cuda.is_cuda = True
    lost = cuda.context_lost(RuntimeError("Failed to synchronize device cuda:0: Warp CUDA error 700: an illegal "
                                          "memory access was encountered"))
    assert lost and "error 700" in lost
    assert cuda.context_lost(RuntimeError("Warp CUDA error 701: too many resources requested")) is None
    assert cuda.context_lost(RuntimeError("Failed to allocate 4194304 bytes on device 'cuda:0'")) is None
    cpu = object.__new__(WarpDevice)
    cpu.is_cuda = False
    assert cpu.context_lost(RuntimeError("Warp CUDA error 700: illegal address")) is None


def test_a_launch_cuda_refuses_for_its_registers_is_skipped_with_the_reason():
    """On the H100 Warp's read ceiling at 1024 threads a block raised CUDA error 701 (too many
    resources requested): a shape the device cannot take, skipped as an over-limit shape is."""
    from gpgpu.backends.warp import WarpDevice
    from gpgpu.harness.measure import _failed_or_unlaunchable

    cuda = object.__new__(WarpDevice)
    cuda.is_cuda = True
    refused = RuntimeError("Error launching kernel: ceiling_read on device cuda:0: Warp CUDA error 701: "
                           "too many resources requested for launch")
    got = _failed_or_unlaunchable({"timer": "t"}, cuda, refused)
    assert got["status"] == "skipped" and "CUDA error 701" in got["reason"]
    other = _failed_or_unlaunchable({"timer": "t"}, cuda, RuntimeError("Warp CUDA error 700: illegal address"))
    assert other["status"] == "failed" and "error 700" in other["reason"]
    cpu = object.__new__(WarpDevice)
    cpu.is_cuda = False
    assert _failed_or_unlaunchable({"timer": "t"}, cpu, refused)["status"] == "failed"
