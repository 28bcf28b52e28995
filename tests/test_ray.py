"""The Ray executor on a local cluster of this machine (a head that holds no device and worker
nodes on this host, each advertising the CPU devices numpy:cpu and null:cpu): the same cells and
verdicts as the local executor, records streamed into the head's database, the cells of a
killed node measured again on another node and stored once, and a head interrupted with Ctrl-C
(a `gpgpu run --executor ray --address` process) keeping its cells for a `--resume` through Ray."""

from __future__ import annotations

import json
import os
import signal
import sqlite3
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

ray = pytest.importorskip("ray", reason="the ray extra is not installed (pip install 'gpgpu-bench[ray]')")

from gpgpu import plugins  # noqa: E402
from gpgpu.harness import matrix as matrix_mod  # noqa: E402
from gpgpu.harness import runner  # noqa: E402
from gpgpu.harness.executors.ray_resources import node_resources  # noqa: E402
from gpgpu.harness.results import load, parse_run_ref  # noqa: E402
from gpgpu.workloads.spec import Cell  # noqa: E402

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
DEVICES = ("numpy:cpu", "null:cpu")
FAULTS = """
[[faults]]
variants = ["ok", "wrong", "raise"]
n = [100, 1000]
"""
QUICK_MEASURE = """
[measure]
budget_s = 0.01
min_samples = 2
max_samples = 2
warmup = 0
end_to_end_budget_s = 0.0
"""  # two samples a cell, no warmup: these tests time nothing
SLOW = QUICK_MEASURE + """
[[faults]]
variants = ["slow"]
n = [10, 20, 30, 40, 50, 60, 70, 80, 90, 100, 110, 120]
delay_ms = [400]
"""
RESUMABLE = QUICK_MEASURE + """
[[reduce]]
variants = ["library"]
n = [1000, 4096]
op = ["sum", "min", "max", "dot"]

[[faults]]
variants = ["ok", "wrong", "raise"]
n = [100, 1000]

[[faults]]
variants = ["slow"]
n = [10, 20, 30, 40, 50, 60, 70, 80, 90, 100, 110, 120, 130, 140, 150, 160]
delay_ms = [150]
"""
# a node's death is noticed within about a second, not Ray's default of several
FAST_HEALTH_CHECKS = {"health_check_initial_delay_ms": 0, "health_check_period_ms": 300,
                      "health_check_failure_threshold": 3}


@pytest.fixture(scope="module")
def cluster():
    from ray.cluster_utils import Cluster

    saved = {k: os.environ.get(k) for k in ("GPGPU_PLUGINS", "PYTHONPATH")}
    os.environ["GPGPU_PLUGINS"] = "null_plugin"  # the nodes' workers inherit it, as their DeviceWorkers do
    os.environ["PYTHONPATH"] = os.pathsep.join(filter(None, [str(HERE), saved["PYTHONPATH"]]))
    plugins.load()
    found = runner.discover()
    devices = [d for d in runner.available_devices(found) if d["slug"] in DEVICES]
    assert sorted(d["slug"] for d in devices) == sorted(DEVICES)
    resources = node_resources(devices)
    try:
        made = Cluster(initialize_head=True, head_node_args={
            "num_cpus": 0, "_system_config": FAST_HEALTH_CHECKS})
        nodes = [made.add_node(num_cpus=1, resources=resources) for _ in range(2)]
        ray.init(address=made.address, log_to_driver=False, include_dashboard=False)
        made.wait_for_nodes()
    except Exception as exc:  # noqa: BLE001 - Ray's own reason is the skip's
        pytest.skip(f"Ray cannot start a local cluster here: {type(exc).__name__}: {exc}")
    made.resources, made.workers = resources, nodes
    yield made
    ray.shutdown()
    made.shutdown()
    for key, value in saved.items():
        if value is None:
            os.environ.pop(key, None)
        else:
            os.environ[key] = value


def quick_plus_faults(tmp_path: Path) -> Path:
    path = tmp_path / "quick-faults.toml"
    path.write_text(matrix_mod.preset("quick").read_text() + FAULTS)
    return path


def run(matrix_path: Path, db: Path, executor: str, workloads: list[str], backends: list[str], **extra) -> dict:
    matrix = matrix_mod.load(matrix_path)
    selection = matrix_mod.Selection(workloads=workloads, backends=backends)
    measure = dict(matrix.measure)
    measure.pop("timeout_s", None)
    options = runner.RunOptions(database=str(db), measure=measure, timeout_s=60, ceilings=False,
                                executor=executor, **extra)
    run_id = runner.run(matrix, selection, options, ["run", "--executor", executor])
    return load(parse_run_ref(f"{db}#{run_id}"))


def verdicts(run: dict) -> dict[str, str]:
    return {c["key"]: c["status"] for c in run["cells"]}


def test_ray_gives_the_local_cells_and_verdicts_streamed_from_its_nodes(cluster, tmp_path):
    matrix = quick_plus_faults(tmp_path)
    selection = (["reduce", "faults"], ["numpy", "null"])
    local = run(matrix, tmp_path / "local.sqlite", "local", *selection)
    remote = run(matrix, tmp_path / "ray.sqlite", "ray", *selection)
    assert verdicts(remote) == verdicts(local)
    assert remote["status"] == "complete" and len(remote["cells"]) == len(local["cells"]) >= 16
    assert set(verdicts(remote).values()) == {"verified", "skipped", "failed"}
    worker_ids = {n.node_id for n in cluster.workers}
    measured = [c for c in remote["cells"] if "executor" in c["detail"]]
    assert measured and all(c["detail"]["executor"]["node_id"] in worker_ids for c in measured)
    assert all(c["detail"]["executor"]["attempt"] == 1 for c in measured)
    # a device's cells go out in batches, one task each, measured back to back on its node
    assert max(c["detail"]["executor"]["batch_size"] for c in measured) > 1
    # each device's record names the nodes that advertised it; the provenance says how it ran
    assert {len(remote["devices"][s]["ray_nodes"]) for s in DEVICES} == {2}
    assert remote["provenance"]["executions"][0]["executor"] == "ray"
    assert local["provenance"]["executions"][0]["executor"] == "local"


def test_a_killed_nodes_cells_are_measured_again_elsewhere_and_land_once(cluster, tmp_path):
    doomed = cluster.add_node(num_cpus=1, resources=cluster.resources)
    cluster.wait_for_nodes()
    matrix, db = tmp_path / "slow.toml", tmp_path / "ray.sqlite"
    matrix.write_text(SLOW)
    killed_at: list[float] = []

    def kill_once_it_measured_a_cell() -> None:
        # the head hands a node its next cell as soon as one lands: killed 0.3 s later, it is
        # mid-cell (a cell takes 3 launches of 0.4 s)
        landed = f"SELECT count(*) FROM cells WHERE detail LIKE '%{doomed.node_id}%'"
        deadline = time.time() + 120
        while time.time() < deadline:
            time.sleep(0.05)
            if db.exists() and _count(db, landed) >= 1:
                time.sleep(0.3)  # its next cell has been handed out and started by now
                kill_node(cluster, doomed)
                killed_at.append(time.time())
                return

    killer = threading.Thread(target=kill_once_it_measured_a_cell, daemon=True)
    killer.start()
    done = run(matrix, db, "ray", ["faults"], ["null"])
    killer.join(10)
    assert killed_at, "the node was never killed"
    keys = [c["key"] for c in done["cells"]]
    assert len(keys) == len(set(keys)) == 12 and done["status"] == "complete"
    assert {c["status"] for c in done["cells"]} == {"verified"}
    retried = [c for c in done["cells"] if c["detail"]["executor"]["attempt"] > 1]
    assert retried, "no cell was in flight on the killed node"
    for cell in retried:
        assert cell["detail"]["executor"]["node_id"] != doomed.node_id
        assert cell["detail"]["executor"]["lost"]  # why its first attempt did not land


def kill_node(cluster, node) -> None:
    """A node lost at once: its worker processes (the raylet's descendants) and then the node.
    Removing the node alone leaves a worker mid-task alive long enough to return its result."""
    raylet = node.all_processes["raylet"][0].process.pid
    for pid in _descendants(raylet):
        try:
            os.kill(pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
    cluster.remove_node(node, allow_graceful=False)


def _descendants(pid: int) -> list[int]:
    parents = {}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        parents.setdefault(int(fields[1]), []).append(int(stat.parent.name))
    found, todo = [], [pid]
    while todo:
        children = parents.get(todo.pop(), [])
        found += children
        todo += children
    return found


def _rows(db: Path, sql: str) -> list[tuple]:
    with sqlite3.connect(db) as con:
        return con.execute(sql).fetchall()


def test_an_interrupted_ray_head_keeps_its_cells_and_resume_through_ray_finishes_the_plan(cluster, tmp_path):
    matrix, db = tmp_path / "resumable.toml", tmp_path / "ray.sqlite"
    matrix.write_text(RESUMABLE)
    # the head is a CLI process, as a user runs it: SIGINT is its Ctrl-C
    head = [sys.executable, "-m", "gpgpu", "run", "--executor", "ray", "--address", cluster.address, "--db", str(db)]
    proc = subprocess.Popen([*head, "--matrix", str(matrix), "--backend", "numpy", "--backend", "null",
                             "--timeout", "60"], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    stored = "SELECT count(*) FROM cells"
    deadline = time.time() + 180
    while time.time() < deadline and proc.poll() is None:
        time.sleep(0.1)
        if db.exists() and _count(db, stored) >= 6:
            break
    proc.send_signal(signal.SIGINT)  # mid-run: some cells stored, others in flight or queued
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err  # the CLI's "interrupted, cells kept" exit
    assert "interrupted; measured cells are kept" in err and "--resume" in err
    kept = _rows(db, "SELECT id, key, status, samples, detail FROM cells ORDER BY id")
    plan = json.loads(_rows(db, "SELECT matrix FROM runs")[0][0])["plan"]
    planned = {Cell(w, v, slug, tuple(tuple(kv) for kv in params)).key()
               for slug, rows in plan["cells"].items() for w, v, params in rows}
    assert len(planned) >= 30
    assert 6 <= len(kept) < len(planned) and len({k for _, k, *_ in kept}) == len(kept)
    assert _rows(db, "SELECT status FROM runs") == [("interrupted",)]

    resumed = subprocess.run([*head, "--resume"], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert resumed.returncode == 0, resumed.stderr
    done = load(parse_run_ref(str(db)))
    keys = [c["key"] for c in done["cells"]]
    assert len(keys) == len(set(keys)) and set(keys) == planned and done["status"] == "complete"
    # the cells stored before the interrupt are the same rows, untouched
    again = {row[0]: row for row in _rows(db, "SELECT id, key, status, samples, detail FROM cells")}
    assert all(again[row[0]] == row for row in kept)
    assert [e["executor"] for e in done["provenance"]["executions"]] == ["ray", "ray"]
    measured = [c for c in done["cells"] if c["id"] > kept[-1][0] and "executor" in c["detail"]]
    assert measured and all(c["detail"]["executor"]["name"] == "ray" for c in measured)
    # the same verdicts as an uninterrupted local run of the matrix
    local = run(matrix, tmp_path / "local.sqlite", "local", ["reduce", "faults"], ["numpy", "null"])
    assert verdicts(done) == verdicts(local)
    assert set(verdicts(done).values()) == {"verified", "failed"}


def _count(db: Path, sql: str) -> int:
    try:
        return _rows(db, sql)[0][0]
    except sqlite3.OperationalError:  # the head has not made its tables yet
        return 0
