"""How one cell is measured (DESIGN.md): verify before timing, warm up, repeat to a noise target
or a time budget with the device timer, verify again, then time end to end where it applies."""

from __future__ import annotations

import statistics
import time
import traceback
from dataclasses import dataclass
from typing import Any, Callable

from gpgpu.backends.base import clock_for
from gpgpu.errors import KernelBuildError, Skip
from gpgpu.harness.stats import Stats
from gpgpu.harness.telemetry import THROTTLED_FRACTION
from gpgpu.workloads.common import unavailable_host_memory
from gpgpu.workloads.spec import Cell, Launch, Workload

WALL_TIMER = "wall+sync"  # a host-timed launch's timer (Launch.host_timed)
# One turn of paired timing (compare --confirm's paired rounds, tune's settling): a warm-up launch,
# then samples for ~30 ms (at least 3); no noise target, the turns are the repetition. A run's own
# [measure] settings are for whole cells and would make turns too long.
TURN_MEASURE = {"warmup": 1, "min_samples": 5, "budget_s": 0.03, "noise_target": 0.0}


@dataclass(frozen=True)
class MeasureConfig:
    """The stopping rule: stop once there are `min_samples` and the median's relative standard
    error is under `noise_target`; or once `budget_s` is spent with at least 3 samples (a slow
    kernel); or after 4 x budget whatever the count (a kernel slower than the budget itself)."""

    warmup: int = 2
    min_samples: int = 10
    max_samples: int = 2000
    budget_s: float = 1.0
    noise_target: float = 0.005
    end_to_end_budget_s: float = 0.5
    clock_warmup_s: float = 1.0

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> "MeasureConfig":
        return cls(**{k: v for k, v in data.items() if k in cls.__dataclass_fields__})


def measure(cell: Cell, workload: Workload, device, inputs: dict, reference: dict,
            config: MeasureConfig, sampler=None) -> dict[str, Any]:
    """Everything stored for one cell. Never raises for a cell-level problem. `sampler` (a
    harness.telemetry.Sampler, NVIDIA GPUs only) records clocks, power and energy while timed."""
    record: dict[str, Any] = {"timer": device.info.timer}
    unavailable = unavailable_host_memory(cell.p, device.info.host_memory)
    if unavailable:  # checked once here, not in every setup
        return {**record, "status": "skipped", "reason": unavailable}
    try:
        setup = workload.setup_for(cell.variant, cell.backend)
        launch = setup(cell, device, inputs)
    except Skip as skip:
        return {**record, "status": "skipped", "reason": skip.reason}
    except KernelBuildError as exc:
        return {**record, "status": "failed", "reason": str(exc),
                "error": {"build_log": exc.log, "options": exc.options, "source": exc.source_path}}
    except Exception as exc:  # a driver or setup error is this cell's failure, not the run's
        return _failed_or_unlaunchable(record, device, exc)
    if launch.host_timed:
        record["timer"] = WALL_TIMER
    try:
        return {**record, **_verify_and_time(cell, workload, device, launch, inputs, reference, config, sampler)}
    except Skip as skip:
        return {**record, "status": "skipped", "reason": skip.reason}
    except Exception as exc:
        return _failed_or_unlaunchable(record, device, exc)


def _failed_or_unlaunchable(record: dict, device, exc: Exception) -> dict[str, Any]:
    """A launch the device refuses outright (Device.unlaunchable) is skipped with its reason; any
    other error fails the cell, with its trace."""
    reason = device.unlaunchable(exc) if hasattr(device, "unlaunchable") else None
    if reason:
        return {**record, "status": "skipped", "reason": reason}
    failed = {**record, "status": "failed", "reason": _one_line(exc), "error": {"trace": traceback.format_exc()}}
    lost = device.context_lost(exc) if hasattr(device, "context_lost") else None
    if lost:  # the worker (runner.DeviceWorker) restarts before the next cell
        failed.update(context_lost=lost, reason=f"{failed['reason'][:300]} ({lost})")
    return failed


def _verify_and_time(cell, workload, device, launch: Launch, inputs, reference, config, sampler=None) -> dict:
    out: dict[str, Any] = {"occupancy": launch.occupancy, "launch_shape": launch.launch_shape}
    if launch.check_context:
        out["check_context"] = launch.check_context
    if launch.own_traffic is not None:
        out["own_traffic"] = {"bytes_read": launch.own_traffic.bytes_read,
                              "bytes_written": launch.own_traffic.bytes_written}
    before = run_and_check(cell, workload, device, launch, inputs, reference)
    out["check"] = before.as_dict()
    if not before.ok:
        return {**out, "status": "failed", "reason": f"verification failed before timing: {before.detail}"}
    if sampler is None:
        samples, walls = time_kernel(device, launch, config)
    else:
        warmed = warm_clocks(device, launch, sampler, config.clock_warmup_s)
        with sampler.window() as window:
            samples, walls = time_kernel(device, launch, config)
        out["telemetry"] = window.summary(launches=len(samples) + config.warmup)
        if warmed:
            out["telemetry"]["clock_warmup"] = warmed
    after = run_and_check(cell, workload, device, launch, inputs, reference)
    out["check_after"] = after.as_dict()
    out["samples"] = samples
    out["stats"] = Stats.from_samples(samples).as_dict()
    out["timer_check"] = timer_check(samples, walls)
    if not after.ok:
        return {**out, "status": "failed", "reason": f"verification failed after timing: {after.detail}"}
    if launch.end_to_end is not None:
        e2e = _time_end_to_end(device, launch, config)
        out["end_to_end"] = {"samples": e2e, "stats": Stats.from_samples(e2e).as_dict(), "timer": WALL_TIMER}
        below = end_to_end_below_kernel(out["stats"]["median"], out["end_to_end"]["stats"]["median"])
        if below:
            out["end_to_end"]["below_kernel"] = below
    return {**out, "status": "verified", "reason": ""}


def timer_check(samples: list[float], walls: list[float]) -> dict[str, float]:
    """The device timer's median beside the wall clock around the same launches: on a long
    kernel the two agree when the device timer is right; a device time above the wall's is
    impossible (the readout flags both; gpgpu/readout/timers.py)."""
    return {"device_s": statistics.median(samples), "wall_s": statistics.median(walls)}


def end_to_end_below_kernel(kernel_s: float, e2e_s: float, slack: float = 0.02) -> str:
    """An upload + kernel + download cannot take less than the kernel: where the medians say so,
    the kernel's timer carries overhead of its own at this size (a wall-clock timer's
    synchronize, an event's resolution), and the cell says so instead of passing either off."""
    if e2e_s < kernel_s * (1 - slack):
        return (f"end-to-end {e2e_s * 1e3:.4g} ms is below the kernel's {kernel_s * 1e3:.4g} ms: at this size the "
                "kernel timer's own overhead dominates; neither time is a bandwidth to trust")
    return ""


def run_and_check(cell, workload, device, launch: Launch, inputs, reference):
    """Reset (if the launch accumulates), run once, synchronize, check against the reference."""
    if launch.reset:
        launch.reset()
    launch.run()
    device.synchronize()
    return workload.check(cell, inputs, reference, launch.outputs(), launch.check_context)


def warm_clocks(device, launch: Launch, sampler, limit_s: float, batch: int = 8) -> dict[str, Any] | None:
    """Launch back to back (batches of `batch`, then a synchronize) until the SM clock reaches the
    throttled line (telemetry.THROTTLED_FRACTION of its maximum) or `limit_s` has passed; None when
    it was there already. NVIDIA's driver clocks down a GPU it sees mostly idle, and a GL context
    alone does not hold it up: on an H100 whole GLSL cells ran at 345 of 1980 MHz (2026-12-24),
    3.9 x slower than the same shaders at full clock, while the CUDA and OpenCL cells between them
    held 1980. What happened is stored with the cell; a clock still low is marked throttled."""
    line = THROTTLED_FRACTION * (sampler.max_sm_mhz or 0)
    before = sampler.sm_mhz()
    if not line or before is None or before >= line:
        return None
    start, launches, now = time.perf_counter(), 0, before
    while now is not None and now < line and time.perf_counter() - start < limit_s:
        for _ in range(batch):
            if launch.reset:
                launch.reset()
            launch.run()
            launches += 1
            if time.perf_counter() - start >= limit_s:  # a slow kernel's batch stops at the limit too
                break
        device.synchronize()
        now = sampler.sm_mhz()
    return {"sm_mhz_before": before, "sm_mhz_after": now, "launches": launches,
            "seconds": time.perf_counter() - start}


def time_kernel(device, launch: Launch, config: MeasureConfig) -> tuple[list[float], list[float]]:
    """Device-timer samples, and the wall clock around each (the timer cross-check)."""
    for _ in range(config.warmup):
        if launch.reset:
            launch.reset()
        launch.run()
    device.synchronize()
    samples: list[float] = []
    walls: list[float] = []
    clock = launch_clock(device, launch)
    start = time.perf_counter()
    while len(samples) < config.max_samples:
        if launch.reset:
            launch.reset()  # untimed: the device timer covers `run` only
        before = time.perf_counter()
        samples.append(clock(launch.run))
        walls.append(time.perf_counter() - before)
        if _should_stop(samples, time.perf_counter() - start, config):
            break
    return samples, walls


def fastest_in_turns(device, first: Launch, second: Launch, turns: int,
                     config: MeasureConfig) -> tuple[list[float], list[float]]:
    """Each launch's fastest sample per turn, the two timed in turns (A B B A ...: the halves of a
    turn see the same stretch of the machine's time). compare --confirm's paired rounds and tune's
    settling both time this way."""
    fastest: tuple[list[float], list[float]] = ([], [])
    launches = (first, second)
    for turn in range(turns):
        for index in ((0, 1) if turn % 2 == 0 else (1, 0)):
            samples, _ = time_kernel(device, launches[index], config)
            fastest[index].append(min(samples))
    return fastest


def launch_clock(device, launch: Launch) -> Callable[[Callable[[], Any]], float]:
    """The device timer, or the wall clock around run + synchronize for a host-timed launch."""
    return clock_for(device, launch.host_timed)


def _should_stop(samples: list[float], elapsed: float, config: MeasureConfig) -> bool:
    n = len(samples)
    if elapsed >= 4 * config.budget_s or (elapsed >= config.budget_s and n >= 3):
        return True
    if n < config.min_samples:
        return False
    return Stats.from_samples(samples).median_rel_error <= config.noise_target


def _time_end_to_end(device, launch: Launch, config: MeasureConfig) -> list[float]:
    launch.end_to_end()  # warm-up
    device.synchronize()
    samples: list[float] = []
    start = time.perf_counter()
    while len(samples) < 3 or (time.perf_counter() - start < config.end_to_end_budget_s
                               and len(samples) < config.max_samples):
        t0 = time.perf_counter()
        launch.end_to_end()
        device.synchronize()
        samples.append(time.perf_counter() - t0)
    return samples


def _one_line(exc: BaseException) -> str:
    text = f"{type(exc).__name__}: {exc}".strip().splitlines()
    return text[0][:400] if text else type(exc).__name__
