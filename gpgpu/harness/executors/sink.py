"""Where measured records go: the run's database, in the process that owns it (the runner's, the
Ray head's). Executors hand every record here as it arrives, from one thread only, so the SQLite
connection and the progress callback never see two writers."""

from __future__ import annotations

import json
from typing import Any, Callable

from gpgpu import workloads
from gpgpu.harness.results import Results, now
from gpgpu.workloads.spec import Cell


class CellSink:
    """Stores one cell's record as the runner always did: its traffic and unit of work when it
    verified, committed at once, then the progress callback."""

    def __init__(self, results: Results, run_id: int, total: int, on_progress: Callable | None):
        self.results, self.run_id, self.total, self.on_progress = results, run_id, total, on_progress
        self.done = 0

    def store(self, cell: Cell, record: dict[str, Any]) -> None:
        from gpgpu.harness.runner import Progress

        spec = workloads.get(cell.workload)
        traffic = spec.traffic(cell) if record.get("status") == "verified" else None
        work = spec.work(cell) if traffic is not None else None
        if work is not None:
            record = {**record, "work": {"count": work.count, "unit": work.unit}}
        self.results.add_cell(self.run_id, cell, record, traffic)
        self.done += 1
        if self.on_progress:
            self.on_progress(Progress(self.done, self.total, cell, record))


def note_execution(results: Results, run_id: int, execution: dict[str, Any]) -> None:
    """Append how this pass over the run was executed (executor, parallel mode, device groups,
    warnings) to the run's provenance: a resumed run may be finished another way than it began.
    Results has no provenance update of its own, so this is one read-modify-write here."""
    row = results.db.execute("SELECT provenance FROM runs WHERE id=?", (run_id,)).fetchone()
    provenance = json.loads(row[0]) if row else {}
    provenance.setdefault("executions", []).append({**execution, "started": now()})
    results._write("UPDATE runs SET provenance=? WHERE id=?", (json.dumps(provenance), run_id))
