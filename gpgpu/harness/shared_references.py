"""Float64 references shared by the device workers of one run on one machine.

Every device's worker draws the same inputs for an input state (InputCache seeds them so), so the
float64 reference of that state is the same in every worker. Computed in each, an 8192^2 blur's
reference cost ~11 s per device on the GPU box (five devices: a minute of the `gpu` preset). The
first worker to compute one that took at least MIN_SECONDS stores it in the run's folder; the
others load it. Cheap references are not stored: recomputing them costs less than the file."""

from __future__ import annotations

import hashlib
import os
import pickle
import time
from pathlib import Path
from typing import Any, Callable

MIN_SECONDS = 0.5


class SharedReferences:
    """A folder of pickled references keyed by (seed, reference key); folder None: nothing shared
    (a Ray worker on another machine, say), every reference computed where it is needed."""

    def __init__(self, folder: str | None):
        self.folder = Path(folder) if folder else None

    def get(self, seed: list[int], key: tuple, compute: Callable[[], dict]) -> dict:
        path = self._path(seed, key)
        if path is not None and path.is_file():
            try:
                with path.open("rb") as f:
                    return pickle.load(f)
            except (OSError, pickle.UnpicklingError, EOFError):
                pass  # unreadable (files are renamed into place whole, so not half-written): computed again
        start = time.perf_counter()
        reference = compute()
        if path is not None and time.perf_counter() - start >= MIN_SECONDS:
            self._store(path, reference)
        return reference

    def _path(self, seed: list[int], key: tuple) -> Path | None:
        if self.folder is None or not self.folder.is_dir():
            return None
        digest = hashlib.sha256(repr((seed, key)).encode()).hexdigest()[:32]
        return self.folder / f"{digest}.pickle"

    @staticmethod
    def _store(path: Path, reference: dict[str, Any]) -> None:
        """Written under a name of its own, then renamed: a reader sees the whole file or none.
        A full disk loses the sharing only, never the cell."""
        partial = path.with_suffix(f".{os.getpid()}.partial")
        try:
            with partial.open("wb") as f:
                pickle.dump(reference, f, protocol=pickle.HIGHEST_PROTOCOL)
            os.replace(partial, path)
        except OSError:
            partial.unlink(missing_ok=True)
