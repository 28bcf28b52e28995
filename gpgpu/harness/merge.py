"""`gpgpu merge A.sqlite B.sqlite ... --out all.sqlite`: join runs made on different machines
into one database. Every run is copied whole (its row, its devices, its cells) under a new id and
stays a run of its own, with its provenance untouched but for `merged_from` (the file and id it
came from): two runs are never folded into one. A run already copied into the output (the same
identity: its row, provenance and cells) is left out and said so, so merging again adds
only what is new. A source of another schema is refused before anything is written."""

from __future__ import annotations

import hashlib
import json
import sqlite3
from dataclasses import dataclass, field
from pathlib import Path

from gpgpu.errors import GpgpuError
from gpgpu.harness.results import CELL_COLUMNS, SCHEMA_VERSION, Results

RUN_COLUMNS = ("started", "finished", "status", "command", "seed", "matrix")
DEVICE_COLUMNS = ("slug", "backend", "hardware", "fingerprint", "info")


@dataclass
class Merged:
    copied: list[tuple[str, int, int]] = field(default_factory=list)  # (source, its run id, the new id)
    already: list[tuple[str, int, int]] = field(default_factory=list)  # (source, its run id, the id it has)
    cells: int = 0


def merge(sources: list[str | Path], out: str | Path) -> Merged:
    paths = [Path(s) for s in sources]
    _check_sources(paths, Path(out))
    target = Results(out)
    try:
        merged = Merged()
        known = _identities(target.db)
        for path in paths:
            _copy_runs(path, target.db, known, merged)
        return merged
    finally:
        target.close()


def _check_sources(paths: list[Path], out: Path) -> None:
    """Every source exists, is not the output, and has this gpgpu's schema (one line if not)."""
    if not paths:
        raise GpgpuError("merge needs at least one database to read")
    for path in paths:
        if not path.exists():
            raise GpgpuError(f"no results database at {path}")
        if out.exists() and path.resolve() == out.resolve():
            raise GpgpuError(f"{path} is the output too: name another --out")
        db = sqlite3.connect(f"file:{path.resolve()}?mode=ro", uri=True)
        try:
            version = _schema_version(db, path)
            if version != SCHEMA_VERSION:
                raise GpgpuError(f"{path} has results schema {version}; this gpgpu merges schema {SCHEMA_VERSION} only")
            columns = tuple(r[1] for r in db.execute("PRAGMA table_info(cells)"))
            if columns != CELL_COLUMNS:
                raise GpgpuError(f"{path} has cells columns that differ from schema {SCHEMA_VERSION}'s: "
                                 "it was written by another gpgpu")
        finally:
            db.close()


def _schema_version(db: sqlite3.Connection, path: Path) -> str | int:
    try:
        row = db.execute("SELECT value FROM meta WHERE key='schema_version'").fetchone()
    except sqlite3.DatabaseError as exc:
        raise GpgpuError(f"{path} is not a gpgpu results database ({exc})") from None
    if row is None:
        raise GpgpuError(f"{path} holds no results schema version: is it a gpgpu database?")
    return int(row[0]) if str(row[0]).isdigit() else row[0]


def identity(db: sqlite3.Connection, row: sqlite3.Row) -> str:
    """What makes a run the same run wherever it is copied: its row (provenance without
    merged_from) and every cell's key, status, median and time of measuring."""
    provenance = json.loads(row["provenance"])
    provenance.pop("merged_from", None)
    cells = db.execute("SELECT key, status, median_s, measured_at FROM cells WHERE run_id=? ORDER BY key",
                       (row["id"],)).fetchall()
    basis = [row["started"], row["command"], row["seed"], json.dumps(provenance, sort_keys=True),
             [tuple(c) for c in cells]]
    return hashlib.sha1(json.dumps(basis).encode()).hexdigest()


def _identities(db: sqlite3.Connection) -> dict[str, int]:
    db.row_factory = sqlite3.Row
    return {identity(db, r): r["id"] for r in db.execute("SELECT * FROM runs").fetchall()}


def _copy_runs(path: Path, target: sqlite3.Connection, known: dict[str, int], merged: Merged) -> None:
    source = sqlite3.connect(f"file:{path.resolve()}?mode=ro", uri=True)
    source.row_factory = sqlite3.Row
    try:
        for run in source.execute("SELECT * FROM runs ORDER BY id").fetchall():
            this = identity(source, run)
            same = known.get(this)
            if same is not None:
                merged.already.append((str(path), run["id"], same))
                continue
            new_id = _copy_run(source, target, run, path)
            known[this] = new_id
            merged.copied.append((str(path), run["id"], new_id))
            merged.cells += source.execute("SELECT count(*) FROM cells WHERE run_id=?", (run["id"],)).fetchone()[0]
    finally:
        source.close()


def _copy_run(source: sqlite3.Connection, target: sqlite3.Connection, run: sqlite3.Row, path: Path) -> int:
    """One run, its devices and its cells, in one transaction: a failure leaves no half run."""
    provenance = json.loads(run["provenance"])
    provenance["merged_from"] = {"database": str(path.resolve()), "run_id": run["id"]}
    marks = ", ".join("?" for _ in (*RUN_COLUMNS, "provenance"))
    cells = [c for c in CELL_COLUMNS if c not in ("id", "run_id")]
    try:
        with target:  # commits on success, rolls back on any error
            cur = target.execute(f"INSERT INTO runs ({', '.join(RUN_COLUMNS)}, provenance) VALUES ({marks})",
                                 (*(run[c] for c in RUN_COLUMNS), json.dumps(provenance)))
            new_id = int(cur.lastrowid)
            for device in source.execute("SELECT * FROM devices WHERE run_id=?", (run["id"],)):
                target.execute(f"INSERT INTO devices (run_id, {', '.join(DEVICE_COLUMNS)}) VALUES (?{', ?' * 5})",
                               (new_id, *(device[c] for c in DEVICE_COLUMNS)))
            for cell in source.execute("SELECT * FROM cells WHERE run_id=? ORDER BY id", (run["id"],)):
                target.execute(f"INSERT INTO cells (run_id, {', '.join(cells)}) VALUES (?{', ?' * len(cells)})",
                               (new_id, *(cell[c] for c in cells)))
    except sqlite3.DatabaseError as exc:
        raise GpgpuError(f"merging run {run['id']} of {path}: {exc}") from None
    return new_id
