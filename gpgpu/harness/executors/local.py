"""The local executor: this host's devices, each through its own worker process (runner's
DeviceWorker), device groups in parallel threads and a group's devices one after another
(groups.py decides which may overlap). The threads only measure; every record comes back to the
calling thread, which alone writes the database (sink.py)."""

from __future__ import annotations

import queue
import shutil
import tempfile
import threading
from typing import Any

from gpgpu import workloads
from gpgpu.harness import runner
from gpgpu.harness.executors.busy import BusyBoard
from gpgpu.harness.executors.groups import check_mode, device_groups, shared_hardware_warning
from gpgpu.harness.executors.sink import CellSink, note_execution
from gpgpu.workloads.spec import Cell

POLL_S = 0.2  # how often the storing thread looks up from its queue (Ctrl-C lands between looks)


class LocalExecutor:
    name = "local"

    def __init__(self, parallel: str = "auto"):
        self.parallel = check_mode(parallel)
        self._stop = threading.Event()
        self._workers: dict[str, runner.DeviceWorker] = {}  # device -> its worker, while measuring
        self._board = BusyBoard()
        self._references: str | None = None  # the folder of shared references, while measuring

    def discover(self) -> dict[str, Any]:
        return runner.discover()

    def close(self) -> None:
        """Nothing outlives a run here: each group stops its own workers."""

    def measure(self, todo: dict[str, list[Cell]], skips: dict[str, str], options, devices: list[dict[str, Any]],
                sink: CellSink) -> bool:
        """Measure every cell of `todo`; True when all of them were measured."""
        infos = [d for d in devices if todo.get(d["slug"])]
        groups = device_groups(infos, self.parallel)
        warning = shared_hardware_warning(infos, groups) if self.parallel == "all" else None
        note_execution(sink.results, sink.run_id, {"executor": self.name, "parallel": self.parallel,
                                                   "groups": groups, **({"warning": warning} if warning else {})})
        fingerprints = {d["slug"]: d["fingerprint"] for d in infos}
        # the workers' float64 references, shared for the length of this measure (see shared_references)
        self._references = tempfile.mkdtemp(prefix="gpgpu-references-")
        events: queue.Queue = queue.Queue()
        threads = [threading.Thread(target=self._run_group, daemon=True, name=f"gpgpu-group-{i}",
                                    args=(group, todo, skips, options, fingerprints, events))
                   for i, group in enumerate(groups)]
        for thread in threads:
            thread.start()
        try:
            self._store_until_done(events, len(threads), sink)
        except BaseException:  # Ctrl-C or a failed write: stop measuring, keep what was stored
            self._abandon(threads)
            raise
        finally:
            shutil.rmtree(self._references, ignore_errors=True)
        return True

    def _store_until_done(self, events: queue.Queue, running: int, sink: CellSink) -> None:
        while running:
            try:
                kind, payload = events.get(timeout=POLL_S)
            except queue.Empty:
                continue
            if kind == "cell":
                sink.store(*payload)
            elif kind == "error":
                raise payload
            else:
                running -= 1

    def _abandon(self, threads: list[threading.Thread]) -> None:
        """Kill the workers mid-cell (their cells are not stored) and let the threads wind down."""
        self._stop.set()
        for worker in list(self._workers.values()):
            if worker.proc is not None and worker.proc.is_alive():
                worker.proc.kill()
        for thread in threads:
            thread.join(10)

    def _run_group(self, group: list[str], todo, skips, options, fingerprints, events: queue.Queue) -> None:
        try:
            for slug in group:
                if self._stop.is_set():
                    break
                self._run_device(slug, todo[slug], skips, options, fingerprints.get(slug),
                                 lambda cell, record: events.put(("cell", (cell, record))))
        except BaseException as exc:  # noqa: BLE001 - handed to the storing thread, which raises it
            events.put(("error", exc))
        finally:
            events.put(("done", None))

    def _run_device(self, slug: str, cells: list[Cell], skips, options, fingerprint, emit) -> None:
        """One device's cells in plan order (ceilings first), as the serial runner measured them."""
        worker_options = {"seed": options.seed, "measure": options.measure, "kernel_dir": options.kernel_dir,
                          "references": self._references}
        cached = {} if options.fresh_ceilings else runner._cached_ceilings(fingerprint, cells)
        measured_ceilings: dict[str, dict] = {}
        worker = self._workers[slug] = runner.DeviceWorker(slug, worker_options)
        try:
            for cell in cells:
                if self._stop.is_set():
                    return  # a partial set of ceilings is not cached
                record = skip_or_cached(cell, skips, cached)
                if record is None:
                    record = self._measure(worker, slug, cell, options.timeout_s)
                    if cell.workload == workloads.CEILING:
                        measured_ceilings[cell.key()] = record
                emit(cell, record)
                if measured_ceilings and cell.workload != workloads.CEILING:
                    runner._keep_ceilings(fingerprint, measured_ceilings)
                    measured_ceilings = {}
        finally:
            worker.stop()
            self._workers.pop(slug, None)
        runner._keep_ceilings(fingerprint, measured_ceilings)

    def _measure(self, worker, slug: str, cell: Cell, timeout_s: float) -> dict[str, Any]:
        self._board.begin(slug)
        try:
            record = runner._measure_cell(worker, cell, timeout_s)
        finally:
            busy = self._board.end(slug)
        record["concurrent_with"] = busy  # the other devices measuring while this cell was
        return record


def skip_or_cached(cell: Cell, skips: dict[str, str], cached: dict[str, dict]) -> dict[str, Any] | None:
    """The record of a cell that needs no measuring (a planned skip, a cached ceiling), else None."""
    if cell.key() in skips:
        return {"status": "skipped", "reason": skips[cell.key()]}
    return cached.get(cell.key())
