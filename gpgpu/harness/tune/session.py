"""A tune as a run of the results database: every evaluated point is a cell, measured by the
harness's worker (verified before and after timing, the per-cell timeout, a fresh worker after a
crash) and committed as it is measured, so `gpgpu show` and `gpgpu report` read a tune like any
run. The run's stored matrix keeps the tune's settings under "tune" and, as its plan, the cells
evaluated so far (a `gpgpu run --resume` of it has nothing left to measure). A resumed tune
replays the same seeded search: each point it proposes that the run already holds is answered
from the stored cell, not measured again."""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any, Callable

from gpgpu import workloads
from gpgpu.errors import GpgpuError
from gpgpu.harness import provenance, runner
from gpgpu.harness.matrix import matches
from gpgpu.harness.plan import Plan
from gpgpu.harness.results import Results
from gpgpu.harness.tune.budget import Budget
from gpgpu.harness.tune.search import Outcome
from gpgpu.harness.tune.space import SearchSpace
from gpgpu.workloads.spec import Cell

SOURCE = "gpgpu tune"
# a tune measures many points: a short timing budget per cell, enough samples for the compare test
MEASURE = {"budget_s": 0.2, "min_samples": 10, "max_samples": 400, "noise_target": 0.01, "warmup": 2,
           "end_to_end_budget_s": 0.0}


@dataclass
class TuneSettings:
    space: SearchSpace
    strategy: str
    budget: Budget
    seed: int  # the search's seed and the inputs' seed
    measure: dict[str, Any]
    timeout_s: float = 60.0

    def as_dict(self) -> dict[str, Any]:
        return {"space": self.space.as_dict(), "strategy": self.strategy, "budget": self.budget.as_dict(),
                "seed": self.seed, "timeout_s": self.timeout_s}

    @classmethod
    def from_run(cls, run: dict[str, Any]) -> "TuneSettings":
        stored = run["matrix"].get("tune")
        if stored is None:
            raise GpgpuError(f"run {run['id']} of {run['database']} is not a tune (made by {run['command']!r})")
        return cls(SearchSpace.from_dict(stored["space"]), stored["strategy"], Budget.from_dict(stored["budget"]),
                   stored["seed"], run["matrix"].get("measure", {}), stored.get("timeout_s", 60.0))


def find_device(pattern: str | None, kernel_backends: tuple[str, ...]) -> dict[str, Any]:
    """The device a tune runs on: the one --device names (a slug or a prefix), else the first
    device of the first kernel backend available."""
    found = runner.discover()
    devices = runner.available_devices(found)
    slugs = [d["slug"] for d in devices]
    if pattern is None:
        mine = [d for d in devices if d["backend"] in kernel_backends]
        if not mine:
            raise GpgpuError(f"no kernel device here to tune on; devices: {', '.join(slugs) or '(none)'}")
        return mine[0]
    mine = [d for d in devices if matches(pattern, d["slug"])]
    if not mine:
        backend = pattern.split(":", 1)[0]
        reason = (found.get(backend) or {}).get("reason")
        why = f" (backend {backend}: {reason})" if reason else ""
        raise GpgpuError(f"no device {pattern!r} here{why}; devices: {', '.join(slugs) or '(none)'}")
    return mine[0]


class TuneSession:
    """Opens (or reopens) the tune's run and evaluates points as stored cells."""

    def __init__(self, database: str, settings: TuneSettings, device: dict[str, Any], argv: list[str],
                 resume: int | None = None, kernel_dir: str | None = None,
                 on_cell: Callable[[Cell, dict], None] | None = None):
        self.settings, self.device, self.on_cell = settings, device, on_cell
        self.results = Results(database)
        self.run_id = resume if resume is not None else self._start(argv, kernel_dir)
        stored = self.results.run(self.run_id)
        self.stored = {c["key"]: c for c in stored["cells"]}
        self.matrix = stored["matrix"]
        self.results.add_device(self.run_id, device)
        self.worker = runner.DeviceWorker(device["slug"], {"seed": settings.seed, "measure": settings.measure,
                                                           "kernel_dir": kernel_dir})
        self.measured = 0  # cells measured by this session (a resume reuses the stored ones)

    def _start(self, argv: list[str], kernel_dir: str | None) -> int:
        prov = provenance.collect(argv, kernel_dir)
        prov["specs"] = {name: workloads.get(name).summary() for name in (*workloads.names(), workloads.CEILING)}
        space = self.settings.space
        sweep = {"variants": [space.variant], **{k: list(v) for k, v in space.axes.items()},
                 **{k: [v] for k, v in space.fixed.items()}}
        matrix = {"source": SOURCE, "measure": self.settings.measure, "sweeps": {space.workload: [sweep]},
                  "selection": {"workloads": [space.workload], "variants": [space.variant], "backends": [],
                                "devices": [space.device], "overrides": {}},
                  "ceilings": False, "plan": Plan(cells={space.device: []}).as_dict(),
                  "tune": self.settings.as_dict()}
        return self.results.start_run(prov["command"], self.settings.seed, matrix, prov)

    def evaluate(self, point: dict[str, Any]) -> Outcome:
        cell = self.settings.space.cell(point)
        record = self.stored.get(cell.key())
        if record is not None:
            return Outcome(record["status"], record.get("median_s"), float(record["detail"].get("wall_s") or 0.0),
                           reused=True)
        record = self._measure(cell)
        self._store(cell, record)
        stats = record.get("stats") or {}
        return Outcome(record["status"], stats.get("median") if record["status"] == "verified" else None,
                       record["wall_s"])

    def _measure(self, cell: Cell) -> dict[str, Any]:
        started = time.perf_counter()
        try:
            record = self.worker.measure(cell, self.settings.timeout_s)
        except GpgpuError as exc:  # the device could not be opened: this cell fails, the tune goes on
            record = {"status": "failed", "reason": str(exc)}
        record["wall_s"] = round(time.perf_counter() - started, 3)
        self.measured += 1
        return record

    def _store(self, cell: Cell, record: dict[str, Any]) -> None:
        """As the runner stores a cell (traffic and work where verified), and the plan grows by it."""
        spec = workloads.get(cell.workload)
        traffic = spec.traffic(cell) if record.get("status") == "verified" else None
        work = spec.work(cell) if traffic is not None else None
        if work is not None:
            record = {**record, "work": {"count": work.count, "unit": work.unit}}
        self.results.add_cell(self.run_id, cell, record, traffic)
        self.stored[cell.key()] = {"key": cell.key(), "status": record["status"],
                                   "median_s": (record.get("stats") or {}).get("median"),
                                   "detail": {"wall_s": record["wall_s"]}}
        plan = self.matrix["plan"]
        plan["cells"].setdefault(cell.device, []).append(
            [cell.workload, cell.variant, [list(kv) for kv in cell.params]])
        self.results.update_matrix(self.run_id, self.matrix)
        if self.on_cell:
            self.on_cell(cell, record)

    def finish(self, status: str) -> None:
        try:
            self.worker.stop()
            self.results.finish_run(self.run_id, status)
        finally:
            self.results.close()
