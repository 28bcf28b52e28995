"""Runs a matrix: one worker process per device, one device at a time, a per-cell timeout,
a fresh worker after a crash or hang, every cell committed as it is measured."""

from __future__ import annotations

import multiprocessing as mp
import time
from dataclasses import dataclass, field
from typing import Any, Callable

from gpgpu import backends, workloads
from gpgpu.backends.base import DeviceInfo
from gpgpu.errors import GpgpuError
from gpgpu.harness import provenance
from gpgpu.harness.matrix import Matrix, Selection, expand, planned_skips, sweep_skips
from gpgpu.harness.results import Results
from gpgpu.workloads import ceiling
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
            return self.conn.recv()[1]
        except EOFError:
            self.proc.join(5)
            code = self.proc.exitcode
            self.stop()
            return {"status": "crashed", "reason": f"worker process died (exit code {code})"}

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


def plan_cells(matrix: Matrix, selection: Selection, devices: list[dict[str, Any]],
               with_ceilings: bool) -> dict[str, list[Cell]]:
    """Cells per device, ceilings first (every cell's fraction needs them)."""
    slugs = [d["slug"] for d in devices]
    selection.validate(matrix, slugs)
    cells = expand(matrix, slugs, selection)
    if not cells:
        raise GpgpuError("the matrix and filters select no cells on the devices here: "
                         + (", ".join(slugs) or "(no devices)"))
    per_device: dict[str, list[Cell]] = {}
    for info in devices:
        mine = by_inputs([c for c in cells if c.device == info["slug"]])
        if not mine:
            continue
        if with_ceilings and info["backend"] in backends.KERNEL_BACKENDS:
            mine = ceiling.cells_for(DeviceInfo.from_dict(info)) + mine
        per_device[info["slug"]] = mine
    return per_device


def by_inputs(cells: list[Cell]) -> list[Cell]:
    """Cells sharing inputs run back to back: inputs are drawn once per device, and the cells a
    ratio compares (variants of one problem) are measured close together."""
    first_seen: dict[tuple, int] = {}
    for c in cells:
        first_seen.setdefault(_input_key(c), len(first_seen))
    return sorted(cells, key=lambda c: first_seen[_input_key(c)])


def _input_key(cell: Cell) -> tuple:
    spec = workloads.get(cell.workload)
    return (cell.workload, *(cell.p[a] for a in spec.input_axes))


def run(matrix: Matrix, selection: Selection, options: RunOptions, argv: list[str],
        on_progress: Callable[[Progress], None] | None = None) -> int:
    """Measure the matrix into the database; returns the run id. Ctrl-C keeps what was measured."""
    found = discover()
    devices = available_devices(found)
    per_device = plan_cells(matrix, selection, devices, options.ceilings)
    results = Results(options.database)
    try:
        run_id, done = _open_run(results, options, matrix, found, argv)
        if options.resume is not None:  # a resumed run keeps its own seed and stopping rule
            stored = results.run(run_id)
            options.seed, options.measure = stored["seed"], stored["matrix"].get("measure", options.measure)
        for info in devices:
            if info["slug"] in per_device:
                results.add_device(run_id, info)
        todo = {slug: [c for c in cells if c.key() not in done] for slug, cells in per_device.items()}
        skips = planned_skips([c for cells in per_device.values() for c in cells],
                              {d["slug"]: d.get("ignored_axes", {}) for d in devices})
        skips.update(sweep_skips(matrix, list(per_device), selection))
        total = sum(len(c) for c in todo.values())
        status = "interrupted"
        try:
            _measure_all(results, run_id, todo, skips, options, total, on_progress)
            status = "complete"
        finally:
            results.finish_run(run_id, status)
        return run_id
    finally:
        results.close()


def _open_run(results: Results, options: RunOptions, matrix: Matrix, found: dict, argv: list[str]):
    if options.resume is not None:
        results.run(options.resume)  # raises with the valid ids when it does not exist
        return options.resume, results.done_keys(options.resume)
    prov = provenance.collect(argv)
    prov["backends"] = {name: entry["reason"] for name, entry in found.items()}
    run_id = results.start_run(prov["command"], options.seed,
                               {**matrix.as_dict(), "measure": options.measure}, prov)
    return run_id, set()


def _measure_all(results, run_id, todo, skips, options, total, on_progress) -> None:
    worker_options = {"seed": options.seed, "measure": options.measure, "kernel_dir": options.kernel_dir}
    done = 0
    for slug, cells in todo.items():
        if not cells:
            continue
        worker = DeviceWorker(slug, worker_options)
        try:
            for cell in cells:
                if cell.key() in skips:
                    record = {"status": "skipped", "reason": skips[cell.key()]}
                else:
                    record = _measure_cell(worker, cell, options.timeout_s)
                spec = workloads.get(cell.workload)
                traffic = spec.traffic(cell) if record.get("status") == "verified" else None
                results.add_cell(run_id, cell, record, traffic)
                done += 1
                if on_progress:
                    on_progress(Progress(done, total, cell, record))
        finally:
            worker.stop()


def _measure_cell(worker: DeviceWorker, cell: Cell, timeout_s: float) -> dict[str, Any]:
    started = time.perf_counter()
    try:
        record = worker.measure(cell, timeout_s)
    except GpgpuError as exc:  # the device could not be opened: this cell fails, the run goes on
        record = {"status": "failed", "reason": str(exc)}
    record["wall_s"] = round(time.perf_counter() - started, 3)
    return record
