"""Results in SQLite: one file, schema versioned, one row per cell committed as it is measured,
raw samples kept, runs with their provenance."""

from __future__ import annotations

import json
import sqlite3
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

from gpgpu.errors import NOT_INSTALLED, GpgpuError
from gpgpu.workloads.spec import Cell, Traffic

SCHEMA_VERSION = 1
DEFAULT_DB = Path("reports") / "results.sqlite"

SCHEMA = """
CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS runs (
    id INTEGER PRIMARY KEY, started TEXT NOT NULL, finished TEXT, status TEXT NOT NULL,
    command TEXT NOT NULL, seed INTEGER NOT NULL, matrix TEXT NOT NULL, provenance TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS devices (
    run_id INTEGER NOT NULL REFERENCES runs(id), slug TEXT NOT NULL, backend TEXT NOT NULL,
    hardware TEXT NOT NULL, fingerprint TEXT NOT NULL, info TEXT NOT NULL,
    PRIMARY KEY (run_id, slug));
CREATE TABLE IF NOT EXISTS cells (
    id INTEGER PRIMARY KEY, run_id INTEGER NOT NULL REFERENCES runs(id), key TEXT NOT NULL,
    workload TEXT NOT NULL, variant TEXT NOT NULL, backend TEXT NOT NULL, device TEXT NOT NULL,
    params TEXT NOT NULL, status TEXT NOT NULL, reason TEXT NOT NULL DEFAULT '',
    timer TEXT, median_s REAL, min_s REAL, iqr_s REAL, rel_noise REAL, n_samples INTEGER,
    samples TEXT, traffic_kind TEXT, bytes_read INTEGER, bytes_written INTEGER, flops INTEGER,
    gbps REAL, own_gbps REAL, gflops REAL, e2e_median_s REAL, detail TEXT NOT NULL,
    measured_at TEXT NOT NULL, UNIQUE (run_id, key));
"""

CELL_COLUMNS = ("id", "run_id", "key", "workload", "variant", "backend", "device", "params",
                "status", "reason", "timer", "median_s", "min_s", "iqr_s", "rel_noise", "n_samples",
                "samples", "traffic_kind", "bytes_read", "bytes_written", "flops", "gbps",
                "own_gbps", "gflops", "e2e_median_s", "detail", "measured_at")


def now() -> str:
    return datetime.now(timezone.utc).isoformat(timespec="seconds")


class ResultsWriteError(GpgpuError):
    """A write to the results database failed (a full disk, a read-only file): every cell
    committed before it is kept, and the run can be resumed once the cause is gone."""


class Results:
    """A results database. Every write commits, so an interrupted run keeps what it measured.
    Opened read-only (`readonly=True`) by everything that only reads: a committed reference run
    in a read-only checkout reads like any other."""

    def __init__(self, path: str | Path = DEFAULT_DB, readonly: bool = False):
        self.path = Path(path)
        self.readonly = readonly
        try:
            if not readonly:
                self.path.parent.mkdir(parents=True, exist_ok=True)
            uri = f"file:{self.path.resolve()}?mode=ro" if readonly else f"file:{self.path.resolve()}"
            self.db = sqlite3.connect(uri, uri=True)
            self.db.row_factory = sqlite3.Row
            self._migrate()
        except OSError as exc:
            raise GpgpuError(f"cannot create the results database {self.path}: {exc.strerror or exc}; "
                             "name a writable place with --db") from None
        except sqlite3.DatabaseError as exc:
            raise GpgpuError(self._explain(exc)) from None

    def _explain(self, exc: sqlite3.DatabaseError) -> str:
        """One line naming the file, what went wrong and what to do."""
        text = str(exc)
        if "not a database" in text or "malformed" in text:
            return (f"{self.path} is not a readable results database ({text}): it is damaged or another kind of "
                    "file; move it away, or name another with --db")
        if "readonly" in text or "unable to open" in text or "read-only" in text:
            return f"{self.path} cannot be written ({text}): name a writable place with --db"
        if "full" in text:
            return (f"the disk holding {self.path} is full ({text}): every cell committed before is kept; free "
                    "space and continue with --resume")
        return f"{self.path}: {text}"

    def _write(self, sql: str, params: tuple = ()) -> sqlite3.Cursor:
        """Execute and commit one write; a failure leaves the earlier commits as they were."""
        try:
            cur = self.db.execute(sql, params)
            self.db.commit()
            return cur
        except sqlite3.DatabaseError as exc:
            try:
                self.db.rollback()
            except sqlite3.DatabaseError:
                pass
            raise ResultsWriteError(self._explain(exc)) from None

    def _migrate(self) -> None:
        if not self.readonly:
            self.db.executescript(SCHEMA)
        try:
            row = self.db.execute("SELECT value FROM meta WHERE key='schema_version'").fetchone()
        except sqlite3.OperationalError as exc:  # opened read-only: another program's database
            if "no such table" not in str(exc):
                raise
            row = None
        if row is None and self.readonly:
            raise GpgpuError(f"{self.path} holds no results (no schema version): is it a gpgpu database?")
        if row is None:
            self._write("INSERT INTO meta VALUES ('schema_version', ?)", (str(SCHEMA_VERSION),))
        elif int(row[0]) != SCHEMA_VERSION:
            raise GpgpuError(f"{self.path} has results schema {row[0]}; this gpgpu reads {SCHEMA_VERSION}")

    def close(self) -> None:
        self.db.close()

    # ---- writing ---------------------------------------------------------------------------
    def start_run(self, command: str, seed: int, matrix: dict, provenance: dict) -> int:
        cur = self._write(
            "INSERT INTO runs (started, status, command, seed, matrix, provenance) VALUES (?,?,?,?,?,?)",
            (now(), "running", command, seed, json.dumps(matrix), json.dumps(provenance)))
        return int(cur.lastrowid)

    def update_matrix(self, run_id: int, matrix: dict) -> None:
        """Replace a run's stored matrix (a resume that extends the plan to a new device)."""
        self._write("UPDATE runs SET matrix=? WHERE id=?", (json.dumps(matrix), run_id))

    def forget_cells(self, run_id: int, statuses: tuple[str, ...]) -> int:
        """Delete a run's cells of these statuses (a resume then measures them again)."""
        marks = ", ".join("?" for _ in statuses)
        return self._write(f"DELETE FROM cells WHERE run_id=? AND status IN ({marks})", (run_id, *statuses)).rowcount

    def forget_missing_package_skips(self, run_id: int) -> int:
        """Delete a run's cells skipped for a package this machine lacked (errors.missing_package):
        a resume measures them again, now that the package may be there."""
        return self._write("DELETE FROM cells WHERE run_id=? AND status='skipped' AND instr(reason, ?) > 0",
                           (run_id, NOT_INSTALLED)).rowcount

    def finish_run(self, run_id: int, status: str) -> None:
        self._write("UPDATE runs SET finished=?, status=? WHERE id=?", (now(), status, run_id))

    def add_device(self, run_id: int, info: dict) -> None:
        self._write("INSERT OR REPLACE INTO devices VALUES (?,?,?,?,?,?)",
                    (run_id, info["slug"], info["backend"], info["hardware"], info["fingerprint"], json.dumps(info)))

    def add_cell(self, run_id: int, cell: Cell, record: dict, traffic: Traffic | None) -> None:
        verified = record["status"] == "verified"
        stats = (record.get("stats") or {}) if verified else {}  # a failed cell gets no performance figure
        median = stats.get("median")
        own = record.get("own_traffic")
        e2e = (record.get("end_to_end") or {}).get("stats", {}).get("median")
        detail = {k: v for k, v in record.items() if k not in ("samples", "stats", "status", "reason", "timer")}
        detail["stats"] = stats
        row = {
            "run_id": run_id, "key": cell.key(), "workload": cell.workload, "variant": cell.variant,
            "backend": cell.backend, "device": cell.device, "params": json.dumps(cell.p),
            "status": record["status"], "reason": record.get("reason", ""), "timer": record.get("timer"),
            "median_s": median, "min_s": stats.get("min"), "iqr_s": stats.get("iqr"),
            "rel_noise": stats.get("rel_noise"), "n_samples": stats.get("n"),
            "samples": json.dumps(record["samples"]) if verified and "samples" in record else None,
            "traffic_kind": traffic.kind if traffic else None,
            "bytes_read": traffic.bytes_read if traffic else None,
            "bytes_written": traffic.bytes_written if traffic else None,
            "flops": traffic.flops if traffic else None,
            "gbps": traffic.bytes / median / 1e9 if traffic and median else None,
            "own_gbps": (own["bytes_read"] + own["bytes_written"]) / median / 1e9 if own and median else None,
            "gflops": traffic.flops / median / 1e9 if traffic and median and traffic.flops else None,
            "e2e_median_s": e2e, "detail": json.dumps(detail, default=str), "measured_at": now(),
        }
        names = ", ".join(row)
        marks = ", ".join("?" for _ in row)
        self._write(f"INSERT OR REPLACE INTO cells ({names}) VALUES ({marks})", tuple(row.values()))

    # ---- reading ---------------------------------------------------------------------------
    def run_ids(self) -> list[int]:
        return [r[0] for r in self.db.execute("SELECT id FROM runs ORDER BY id")]

    def run(self, run_id: int) -> dict[str, Any]:
        row = self.db.execute("SELECT * FROM runs WHERE id=?", (run_id,)).fetchone()
        if row is None:
            raise GpgpuError(f"no run {run_id} in {self.path}; runs: {', '.join(map(str, self.run_ids())) or '(none)'}")
        run = dict(row)
        run["matrix"] = json.loads(run["matrix"])
        run["provenance"] = json.loads(run["provenance"])
        run["devices"] = {r["slug"]: json.loads(r["info"]) for r in
                          self.db.execute("SELECT * FROM devices WHERE run_id=? ORDER BY slug", (run_id,))}
        run["cells"] = [cell_row(r) for r in
                        self.db.execute("SELECT * FROM cells WHERE run_id=? ORDER BY id", (run_id,))]
        run["database"] = str(self.path)
        return run

    def done_keys(self, run_id: int) -> set[str]:
        return {r[0] for r in self.db.execute("SELECT key FROM cells WHERE run_id=?", (run_id,))}


def cell_row(row: sqlite3.Row) -> dict[str, Any]:
    cell = dict(row)
    cell["params"] = json.loads(cell["params"])
    cell["samples"] = json.loads(cell["samples"]) if cell["samples"] else []
    cell["detail"] = json.loads(cell["detail"])
    return cell


RUN_KINDS = ("run", "import", "verify", "tune")  # what made a run: the gpgpu command that stored it
RUN_FORM = "latest, latest:KIND (KIND: run, import or verify), a run id, or file.sqlite[#id]"


@dataclass(frozen=True)
class RunRef:
    database: Path
    run_id: int | None  # None: the latest (of `kind`, when one is given)
    kind: str | None = None


def parse_run_ref(text: str, default_db: str | Path = DEFAULT_DB) -> RunRef:
    """RUN = latest | latest:KIND | <id> | file.sqlite | file.sqlite#<id>."""
    text = text.strip()
    if text == "latest" or text.startswith("latest:"):
        kind = text.partition(":")[2] or None
        if kind is not None and kind not in RUN_KINDS:
            raise GpgpuError(f"unknown run kind {kind!r} in {text!r}; valid: {', '.join(RUN_KINDS)}")
        return RunRef(Path(default_db), None, kind)
    if text.isdigit():
        return RunRef(Path(default_db), int(text))
    path, _, ident = text.partition("#")
    if not path.endswith((".sqlite", ".db", ".sqlite3")):
        raise GpgpuError(f"RUN must be {RUN_FORM}; got {text!r}")
    if ident and not ident.isdigit():
        raise GpgpuError(f"run id after '#' must be a number; got {ident!r}")
    return RunRef(Path(path), int(ident) if ident else None)


def run_kind(command: str) -> str:
    """`gpgpu import out.json` -> import: the command word that made a run."""
    words = (command or "").split()
    return words[1] if len(words) > 1 and words[0] == "gpgpu" else "run"


def describe(run: dict[str, Any]) -> str:
    """One line naming a run: id, database, what made it and when (what `latest` picked)."""
    return f"run {run['id']} of {run['database']} ({run.get('command') or '?'}, started {run.get('started')})"


def load(ref: RunRef) -> dict[str, Any]:
    if not ref.database.exists():
        raise GpgpuError(f"no results database at {ref.database} (run `gpgpu run` first)")
    results = Results(ref.database, readonly=True)
    try:
        return results.run(ref.run_id if ref.run_id is not None else _latest(results, ref))
    except sqlite3.DatabaseError as exc:  # damage past the header shows when the rows are read
        raise GpgpuError(results._explain(exc)) from None
    finally:
        results.close()


def _latest(results: Results, ref: RunRef) -> int:
    made = [(r[0], run_kind(r[1])) for r in results.db.execute("SELECT id, command FROM runs ORDER BY id")]
    if not made:
        raise GpgpuError(f"{ref.database} holds no runs")
    mine = [i for i, kind in made if ref.kind is None or kind == ref.kind]
    if not mine:
        held = ", ".join(f"{i} ({kind})" for i, kind in made)
        raise GpgpuError(f"{ref.database} holds no run made by `gpgpu {ref.kind}`; its runs: {held}")
    return mine[-1]
