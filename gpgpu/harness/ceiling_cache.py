"""Ceilings kept between runs: measuring a CPU's ceilings streams gigabytes and takes a minute per
device, while they change only with the device, its driver or the ceiling code. Each device's
last ceiling cells are cached under its fingerprint (device, driver, size, host) with a hash of
the ceiling code, for TTL_S; a run that plans exactly those cells takes them from the cache
(marked `cached`, with their age, in the run) unless it asks for fresh ones (--fresh-ceilings).
Peers measured beside the ceilings (clpeak) are kept in the same entry."""

from __future__ import annotations

import hashlib
import json
import time
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

from gpgpu import workloads
from gpgpu.backends import kernelsrc
from gpgpu.backends.base import cache_dir
from gpgpu.workloads.spec import Cell

TTL_S = 7 * 24 * 3600  # a week: long enough to spare every quick run, short enough to notice drift


def code_hash() -> str:
    """Changes when the ceiling kernels or the ceiling spec change."""
    spec = workloads.get(workloads.CEILING)
    parts = [json.dumps(spec.summary(), sort_keys=True)]
    for path in sorted(kernelsrc.path(workloads.CEILING).glob("*")):
        if path.is_file():
            parts.append(path.read_text())
    return hashlib.sha256("\n".join(parts).encode()).hexdigest()[:16]


def _path(fingerprint: str) -> Path:
    return cache_dir("ceilings") / f"{fingerprint}.json"


def load(fingerprint: str) -> dict[str, Any]:
    try:
        return json.loads(_path(fingerprint).read_text())
    except (OSError, ValueError):
        return {}


def cached_records(fingerprint: str, cells: list[Cell], now: float | None = None) -> dict[str, dict] | None:
    """key -> record for every planned ceiling cell, when a fresh entry of the same code has
    them all; None otherwise (measure them)."""
    entry = load(fingerprint)
    now = time.time() if now is None else now
    if entry.get("code") != code_hash() or now - entry.get("measured_at_s", 0) > TTL_S:
        return None
    records = entry.get("records", {})
    if not cells or any(c.key() not in records for c in cells):
        return None
    age = now - entry["measured_at_s"]
    return {c.key(): {**records[c.key()], "cached": {"measured_at": entry["measured_at"], "age_s": round(age),
                                                      "source": str(_path(fingerprint))}}
            for c in cells}


def store(fingerprint: str, records: dict[str, dict]) -> None:
    """Keep a device's freshly measured ceiling records (only a complete, all-verified set)."""
    if not records or any(r.get("status") not in ("verified", "skipped") for r in records.values()):
        return
    entry = load(fingerprint)
    if entry.get("code") == code_hash() and time.time() - entry.get("measured_at_s", 0) <= TTL_S:
        records = {**entry.get("records", {}), **records}  # a resumed run adds to its first part
    entry.update(code=code_hash(), measured_at=datetime.now(timezone.utc).isoformat(timespec="seconds"),
                 measured_at_s=time.time(), records=records)
    try:
        _path(fingerprint).write_text(json.dumps(entry, default=str))
    except OSError:
        pass  # the cache is an optimisation only


def store_peer(fingerprint: str, name: str, figures: dict[str, Any]) -> None:
    entry = load(fingerprint)
    entry.setdefault("peers", {})[name] = figures
    try:
        _path(fingerprint).write_text(json.dumps(entry, default=str))
    except OSError:
        pass


def peers(fingerprint: str) -> dict[str, Any]:
    return load(fingerprint).get("peers", {})
