"""Which devices were busy while a cell was measured, for the provenance of parallel runs."""

from __future__ import annotations

import threading


class BusyBoard:
    """Each device measuring a cell is on the board; a cell leaves with the set of every other
    device that was on it at any moment of its window (there at its start, or arriving later)."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._seen: dict[str, set[str]] = {}  # device busy now -> the others seen during its cell

    def begin(self, slug: str) -> None:
        with self._lock:
            for others in self._seen.values():
                others.add(slug)
            self._seen[slug] = set(self._seen) - {slug}

    def end(self, slug: str) -> list[str]:
        with self._lock:
            return sorted(self._seen.pop(slug, set()))
