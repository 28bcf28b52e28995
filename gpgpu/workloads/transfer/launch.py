"""What every backend's transfer setup shares: the Launch around a timed move, its probe against
the physical cap, the overlap pipeline's probe of both schedules, and the skips with reasons."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np

from gpgpu.backends.base import clock_for
from gpgpu.errors import Skip
from gpgpu.workloads.common import aligned_empty
from gpgpu.workloads.shared.caps import Cap, cap_for, judge
from gpgpu.workloads.spec import Cell, Launch, Traffic
from gpgpu.workloads.transfer import HOST_MEMORY_NAME

PROBE_RUNS = 3  # device-timer runs in setup (untimed), fastest kept: the figure the flag is set by
POISON = 0xFFFFFFFF


@dataclass
class Move:
    """One backend's way to do a cell's transfer.

    run:        the timed transfer (what the device timer brackets; OpenCL: returns events)
    arrived:    the words at the destination, as a host array (untimed)
    calls:      the API calls `run` makes, stored in launch_shape
    moves_data: False where the strategy by design moves nothing (the device reads host memory)
    reset:      untimed step before each run (fresh unified memory for a first touch)
    keep:       what must outlive the cell (the buffers behind mapped views and SVM arrays)
    """

    run: Callable[[], Any]
    arrived: Callable[[], np.ndarray]
    calls: str
    moves_data: bool = True
    reset: Callable[[], None] | None = None
    keep: Any = None


def require_strategy(cell: Cell, info, offered: dict[str, str | None]) -> None:
    """Skip a strategy the backend does not offer, with the device's own host-memory reason
    where the strategy is one of its host-memory strategies, else the backend's (`offered`)."""
    strategy = cell.p["strategy"]
    own = HOST_MEMORY_NAME.get(strategy)
    reason = info.host_memory.get(own) if own in info.host_memory else None
    reason = reason or offered.get(strategy, f"{strategy} is not written for {info.backend}")
    if reason:
        raise Skip(f"strategy={strategy}: {reason}")


def poisoned(count: int) -> np.ndarray:
    """An aligned host array of `count` words set to 0xFFFFFFFF: a download that writes nothing fails."""
    out = aligned_empty(count, np.uint32)
    out.fill(POISON)
    return out


def best_time(device, move: Move, runs: int = PROBE_RUNS, host_timed: bool = False) -> float:
    """The fastest of `runs` timed runs after one warm-up (interference only slows a run): the
    device timer, or the wall clock around run + synchronize where `host_timed`."""
    clock = clock_for(device, host_timed)
    best = math.inf
    for _ in range(runs + 1):
        if move.reset:
            move.reset()
        best = min(best, clock(move.run))
        device.synchronize()
    return best


def transfer_launch(cell: Cell, device, move: Move, cap: Cap | None = None, host_timed: bool = False,
                    **shape: Any) -> Launch:
    """The Launch of a bandwidth or unified cell: `move` timed, its probe judged against the cap
    (launch_shape["zero_copy"] where the figure is above it: no data crossed). `host_timed`: the
    move is host work the device timer does not see (Launch.host_timed)."""
    nbytes = cell.p["bytes"]
    cap = cap or cap_for(device.info, nbytes)
    verdict = judge(nbytes, best_time(device, move, host_timed=host_timed), cap)
    launch_shape = {"calls": move.calls, "bytes": nbytes, "working_set_bytes": 2 * nbytes,
                    "moves_data": move.moves_data, "cap": cap.as_dict(), "probe": verdict.as_dict(),
                    "zero_copy": verdict.zero_copy, **shape}
    return Launch(run=move.run, outputs=lambda: {"data": move.arrived()}, reset=move.reset,
                  own_traffic=None if move.moves_data else Traffic(0, 0, kind="copy"),
                  launch_shape={**launch_shape, "host_timed": host_timed}, host_timed=host_timed)


def overlap_launch(cell: Cell, device, schedules: dict[str, Move], **shape: Any) -> Launch:
    """The Launch of an overlap cell: its own schedule timed; both the serial and the cell's
    overlapped schedule probed in setup, so the cell stores serial_s, overlapped_s and their ratio."""
    mine = schedules[cell.p["schedule"]]
    serial_s = best_time(device, schedules["serial"])
    mine_s = serial_s if cell.p["schedule"] == "serial" else best_time(device, mine)
    launch_shape = {"calls": mine.calls, "bytes": cell.p["bytes"], "chunks": cell.p["chunks"],
                    "working_set_bytes": 3 * cell.p["bytes"], "serial_s": serial_s, "overlapped_s": mine_s,
                    "overlap_ratio": mine_s / serial_s if serial_s > 0 else None, **shape}
    return Launch(run=mine.run, outputs=lambda: {"data": mine.arrived()}, launch_shape=launch_shape)


def chunk_bounds(words: int, chunks: int) -> list[tuple[int, int]]:
    """[start, stop) word ranges of `chunks` near-equal pieces (the first ones a word longer)."""
    base, extra = divmod(words, chunks)
    bounds, start = [], 0
    for i in range(chunks):
        stop = start + base + (1 if i < extra else 0)
        bounds.append((start, stop))
        start = stop
    return bounds


def require_blocking_form(cell: Cell, why_not: str | None) -> None:
    """blocking=no where the strategy has no non-blocking form is a skip with the reason."""
    if cell.p["blocking"] == "no" and why_not:
        raise Skip(f"blocking=no: {why_not}")
