"""Runs a matrix: one worker process per device (devices side by side where their executor allows:
gpgpu/harness/executors), a per-cell timeout, a fresh worker after a crash or hang, every cell
committed as it is measured."""

from __future__ import annotations

import multiprocessing as mp
import time
from dataclasses import dataclass, field
from typing import Any, Callable

from gpgpu import workloads
from gpgpu.errors import GpgpuError
from gpgpu.harness import ceiling_cache
from gpgpu.harness import plan as plan_mod
from gpgpu.harness import provenance
from gpgpu.harness.matrix import Matrix, Selection, matches
from gpgpu.harness.results import Results, ResultsWriteError
from gpgpu.workloads.spec import Cell

STARTUP_TIMEOUT_S = 300.0


def discover(timeout_s: float = STARTUP_TIMEOUT_S) -> dict[str, Any]:
    """Backends and their devices, probed in a child so this process holds no GL/CUDA context."""
    from gpgpu.harness.worker import discover_main

    ctx = mp.get_context("spawn")
    parent, child = ctx.Pipe(duplex=False)
    proc = ctx.Process(target=discover_main, args=(child,), daemon=True)
    proc.start()
    child.close()
    try:
        if not parent.poll(timeout_s):
            raise GpgpuError(f"device discovery did not answer within {timeout_s:.0f} s")
        return parent.recv()
    except EOFError:
        raise GpgpuError(f"device discovery crashed (exit code {proc.exitcode})") from None
    finally:
        proc.join(5)
        if proc.is_alive():
            proc.kill()


def available_devices(found: dict[str, Any]) -> list[dict[str, Any]]:
    return [info for entry in found.values() for info in entry["devices"]]


@dataclass
class RunOptions:
    database: str
    seed: int = 1234
    measure: dict[str, Any] = field(default_factory=dict)
    timeout_s: float = 120.0
    kernel_dir: str | None = None
    resume: int | None = None
    ceilings: bool = True
    fresh_ceilings: bool = False  # measure the ceilings even where the cache has them
    # who measures (gpgpu/harness/executors): local or ray (at `address`, else a Ray of this host);
    # parallel: auto (devices on different hardware side by side), none, or all
    executor: str = "local"
    parallel: str = "auto"
    address: str | None = None


@dataclass
class Progress:
    """What the caller is told after each cell."""

    done: int
    total: int
    cell: Cell
    record: dict[str, Any]


class DeviceWorker:
    """A worker process for one device, restarted after a crash or a timeout."""

    def __init__(self, slug: str, options: dict[str, Any]):
        self.slug, self.options = slug, options
        self.proc = self.conn = None
        self.info: dict[str, Any] | None = None

    def start(self) -> None:
        from gpgpu.harness.worker import worker_main

        ctx = mp.get_context("spawn")
        self.conn, child = ctx.Pipe()
        self.proc = ctx.Process(target=worker_main, args=(self.slug, self.options, child), daemon=True)
        self.proc.start()
        child.close()
        if not self.conn.poll(STARTUP_TIMEOUT_S):
            self.stop()
            raise GpgpuError(f"worker for {self.slug} did not start within {STARTUP_TIMEOUT_S:.0f} s")
        try:
            message = self.conn.recv()
        except EOFError:
            code = self.proc.exitcode
            self.stop()
            raise GpgpuError(f"worker for {self.slug} died while opening the device (exit code {code})") from None
        if message[0] == "error":
            self.stop()
            raise GpgpuError(f"worker could not open {self.slug}: {message[1]}")
        self.info = message[1]

    def measure(self, cell: Cell, timeout_s: float) -> dict[str, Any]:
        if self.proc is None or not self.proc.is_alive():
            self.start()
        self.conn.send({"workload": cell.workload, "variant": cell.variant, "device": cell.device,
                        "params": [list(kv) for kv in cell.params]})
        if not self.conn.poll(timeout_s):
            self.stop()
            return {"status": "timeout", "reason": f"no result within the per-cell timeout of {timeout_s:g} s"}
        try:
            record = self.conn.recv()[1]
        except EOFError:
            self.proc.join(5)
            code = self.proc.exitcode
            self.stop()
            return {"status": "crashed", "reason": f"worker process died (exit code {code})"}
        if record.get("context_lost"):
            self.stop()  # every later call in that process would fail: the next cell starts a fresh one
        return record

    def stop(self) -> None:
        if self.conn is not None and self.proc is not None and self.proc.is_alive():
            try:
                self.conn.send(None)
                self.proc.join(2)
            except (OSError, BrokenPipeError):
                pass
        if self.proc is not None and self.proc.is_alive():
            self.proc.kill()
            self.proc.join(5)
        if self.conn is not None:
            self.conn.close()
        self.proc = self.conn = None


def run(matrix: Matrix, selection: Selection, options: RunOptions, argv: list[str],
        on_progress: Callable[[Progress], None] | None = None) -> int:
    """Measure the matrix into the database; returns the run id. Ctrl-C keeps what was measured.
    A resumed run replays its stored plan (cells already stored are not measured again) and, for
    a device it did not plan, expands its stored matrix and filters for that device."""
    from gpgpu.harness import executors  # here, not at the top: the executors import this module

    executor = executors.create(options)
    found = executor.discover()
    devices = available_devices(found)
    for backend in selection.backends:  # asked for by name: say why it cannot run, not "no cells"
        reason = (found.get(backend) or {}).get("reason")
        if reason:
            raise GpgpuError(f"backend {backend} is unavailable here: {reason}")
    results = Results(options.database)
    try:
        if options.resume is None:
            planned = plan_mod.build(matrix, selection, devices, options.ceilings)
            run_id = _start_run(results, options, matrix, selection, planned, found, argv)
            done: set[str] = set()
        else:
            run_id, planned = _resume_plan(results, options, matrix, selection, devices)
            done = results.done_keys(run_id)
        for info in devices:
            if info["slug"] in planned.cells:
                peers = ceiling_cache.peers(info["fingerprint"])  # clpeak and the like, where measured
                results.add_device(run_id, {**info, "peers": peers} if peers else info)
        todo = {slug: [c for c in cells if c.key() not in done] for slug, cells in planned.cells.items()
                if any(d["slug"] == slug for d in devices)}
        total = sum(len(c) for c in todo.values())
        status = "interrupted"
        try:
            measured_all = _measure_all(results, run_id, todo, planned.skips, options, total, on_progress,
                                        devices, executor)
            status = "complete" if measured_all and not _missing_devices(planned, devices) else "interrupted"
        finally:
            try:
                results.finish_run(run_id, status)
            except ResultsWriteError:
                pass  # the disk that failed the cell fails this too; the cells committed are kept
        return run_id
    finally:
        results.close()
        executor.close()


def _start_run(results: Results, options: RunOptions, matrix: Matrix, selection: Selection,
               planned: plan_mod.Plan, found: dict, argv: list[str]) -> int:
    prov = provenance.collect(argv, options.kernel_dir)
    prov["backends"] = {name: entry["reason"] for name, entry in found.items()}
    # what the code meant by each workload: the readout of this run must not depend on later code
    prov["specs"] = {name: workloads.get(name).summary() for name in (*workloads.names(), workloads.CEILING)}
    stored = {**matrix.as_dict(), "measure": options.measure, "selection": selection.as_dict(),
              "ceilings": options.ceilings, "plan": planned.as_dict()}
    return results.start_run(prov["command"], options.seed, stored, prov)


def _resume_plan(results: Results, options: RunOptions, matrix: Matrix, selection: Selection,
                 devices: list[dict[str, Any]]) -> tuple[int, plan_mod.Plan]:
    """The stored plan of the run being resumed, extended to devices it lacks (expanded from the
    run's own matrix and filters). A run stored before plans were kept is expanded afresh."""
    stored = results.run(options.resume)  # raises with the valid ids when it does not exist
    options.seed, options.measure = stored["seed"], stored["matrix"].get("measure", options.measure)
    saved = stored["matrix"]
    if "plan" not in saved:
        return options.resume, plan_mod.build(matrix, selection, devices, options.ceilings)
    planned = plan_mod.Plan.from_dict(saved["plan"])
    run_matrix = Matrix(saved.get("source", ""), saved.get("measure", {}), saved.get("sweeps", {}))
    run_selection = Selection.from_dict(saved.get("selection", {}))
    new = [d for d in devices if d["slug"] not in planned.cells
           and any(matches(p, d["slug"]) for p in selection.devices)]
    if new:
        run_selection.devices = [d["slug"] for d in new]
        planned.extend(plan_mod.build(run_matrix, run_selection, new, saved.get("ceilings", options.ceilings)))
        results.update_matrix(options.resume, {**saved, "plan": planned.as_dict()})
    return options.resume, planned


def _missing_devices(planned: plan_mod.Plan, devices: list[dict[str, Any]]) -> list[str]:
    present = {d["slug"] for d in devices}
    return [slug for slug in planned.cells if slug not in present]


def _measure_all(results, run_id, todo, skips, options, total, on_progress, devices, executor) -> bool:
    """Hand the cells to the executor (gpgpu/harness/executors), every record stored as it comes
    back; True when every cell of `todo` was measured."""
    from gpgpu.harness.executors.sink import CellSink

    return executor.measure(todo, skips, options, devices, CellSink(results, run_id, total, on_progress))


def _cached_ceilings(fingerprint: str | None, cells: list[Cell]) -> dict[str, dict]:
    planned = [c for c in cells if c.workload == workloads.CEILING]
    if not fingerprint or not planned:
        return {}
    return ceiling_cache.cached_records(fingerprint, planned) or {}


def _keep_ceilings(fingerprint: str | None, records: dict[str, dict]) -> None:
    """Cache a device's ceilings once all were measured (a partial set, say after Ctrl-C, is not)."""
    if fingerprint and records:
        ceiling_cache.store(fingerprint, records)


def _measure_cell(worker: DeviceWorker, cell: Cell, timeout_s: float) -> dict[str, Any]:
    started = time.perf_counter()
    try:
        record = worker.measure(cell, timeout_s)
    except GpgpuError as exc:  # the device could not be opened: this cell fails, the run goes on
        record = {"status": "failed", "reason": str(exc)}
    record["wall_s"] = round(time.perf_counter() - started, 3)
    return record
