"""Helpers of the pytest-benchmark suites (see conftest.py): cells built from the harness's
workload and backend classes, the session's ceilings, and the benchmark body."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import pytest

from gpgpu import backends, workloads
from gpgpu.errors import Skip
from gpgpu.harness.measure import MeasureConfig, measure, run_and_check
from gpgpu.workloads.spec import Cell, Check, Launch, Workload

SEED = 1234
TIMER = "wall+sync"
CEILING_CONFIG = MeasureConfig(warmup=1, min_samples=3, max_samples=50, budget_s=0.2, noise_target=0.02,
                               end_to_end_budget_s=0.0)


_DEVICES: dict[str, Any] = {}


def default_device(backend: str):
    """The backend's first device, opened once per session; skips with the reason when the
    backend is unavailable here."""
    if backend not in _DEVICES:
        reason = backends.availability(backend)
        _DEVICES[backend] = reason if reason else backends.module(backend).open_devices()[0]
    found = _DEVICES[backend]
    if isinstance(found, str):
        pytest.skip(f"{backend} unavailable: {found}")
    return found


@dataclass
class Prepared:
    """One cell ready to launch: what a benchmark times and checks."""

    workload: Workload
    cell: Cell
    device: Any
    launch: Launch
    inputs: dict
    reference: dict

    def check(self) -> Check:
        return run_and_check(self.cell, self.workload, self.device, self.launch, self.inputs, self.reference)

    def target(self) -> None:
        self.launch.run()
        self.device.synchronize()


def prepare(workload_name: str, variant: str, backend: str, params: dict[str, Any]) -> Prepared:
    """Build the cell (axis defaults, then `params`) on the backend's default device; skips with
    the reason where the variant cannot be expressed there."""
    device = default_device(backend)
    spec = workloads.get(workload_name)
    state = {a: params.get(a, spec.axes[a].default[0]) for a in spec.variant_axes(variant)}
    cell = Cell(workload_name, variant, device.info.slug, tuple(state.items()))
    inputs = spec.make_inputs(cell.p, np.random.default_rng(SEED))
    reference = spec.reference(cell.p, inputs)
    try:
        launch = spec.setup_for(variant, backend)(cell, device, inputs)
    except Skip as skip:
        pytest.skip(f"{cell.key()}: {skip.reason}")
    return Prepared(spec, cell, device, launch, inputs, reference)


class Ceilings:
    """Per device and traffic kind, the best ceiling over the device's ceiling sweep, measured
    once per session at the fixed working set. Library backends take the ceiling of a kernel
    backend on the same hardware."""

    def __init__(self, enabled: bool):
        self.enabled = enabled
        self._best: dict[tuple[str, str], tuple[float | None, str]] = {}
        self._cells: dict[tuple[str, str], dict[str, Any]] = {}  # the measured ceiling cell behind each

    def cell(self, device, kind: str) -> dict[str, Any] | None:
        """The ceiling cell measured for get(device, kind), as `gpgpu import` stores it (key,
        params, device, timer, stats, samples, traffic), or None where none was measured."""
        self.get(device, kind)
        return self._cells.get(self._key(device, kind))

    def _key(self, device, kind: str) -> tuple[str, str]:
        return (device.info.hardware if device.info.backend not in backends.KERNEL_BACKENDS
                else device.info.slug, kind)

    def get(self, device, kind: str) -> tuple[float | None, str]:
        """(rate in GB/s or GFLOP/s, where it came from or why there is none)."""
        if not self.enabled:
            return None, "not measured (--no-ceiling)"
        key = self._key(device, kind)
        if key not in self._best:
            self._best[key] = self._measure(device, kind)
        return self._best[key]

    def _measure(self, device, kind: str) -> tuple[float | None, str]:
        if device.info.backend not in backends.KERNEL_BACKENDS:
            for backend in backends.KERNEL_BACKENDS:
                if backends.availability(backend) is None:
                    other = default_device(backend)
                    if other.info.hardware == device.info.hardware:
                        found = self.get(other, kind)
                        if self._key(other, kind) in self._cells:
                            self._cells[self._key(device, kind)] = self._cells[self._key(other, kind)]
                        return found
            return None, f"no kernel backend drives {device.info.hardware} here"
        from gpgpu.workloads import ceiling

        spec = workloads.get("ceiling")
        best: tuple[float | None, str] = (None, f"no {kind} ceiling verified on {device.info.slug}")
        inputs = reference = None
        for cell in ceiling.cells_for(device.info):
            if cell.variant != kind:
                continue
            if inputs is None:
                inputs = spec.make_inputs(cell.p, np.random.default_rng(SEED))
                reference = spec.reference(cell.p, inputs)
            record = measure(cell, spec, device, inputs, reference, CEILING_CONFIG)
            if record["status"] != "verified":
                continue
            traffic = spec.traffic(cell)
            amount = traffic.flops if kind == "fma" else traffic.bytes
            rate = amount / record["stats"]["median"] / 1e9
            if best[0] is None or rate > best[0]:
                best = (rate, f"{kind} ceiling of {device.info.slug}, {cell.key()}")
                self._cells[self._key(device, kind)] = {
                    "cell_key": cell.key(), "workload": cell.workload, "variant": cell.variant, "params": cell.p,
                    "device": device.info.as_dict(), "timer": record.get("timer"), "stats": record["stats"],
                    "samples": record.get("samples"), "launch_shape": record.get("launch_shape"),
                    "traffic": {"bytes_read": traffic.bytes_read, "bytes_written": traffic.bytes_written,
                                "flops": traffic.flops, "kind": traffic.kind}}
        device.release_reused()
        return best


def run_benchmark(benchmark, ceilings: Ceilings, prepared: Prepared) -> None:
    """Verify, time the synchronized launch, verify again, and fill extra_info."""
    before = prepared.check()
    if not before.ok:
        pytest.fail(f"{prepared.cell.key()}: verification failed before timing: {before.detail}")
    launch = prepared.launch
    if launch.reset:  # accumulating launches: the reset stays outside the timed region
        benchmark.pedantic(prepared.target, setup=launch.reset, rounds=20, warmup_rounds=2)
    else:
        benchmark(prepared.target)
    after = prepared.check()
    median = benchmark.stats.stats.median
    traffic = prepared.workload.traffic(prepared.cell)
    ceiling_rate, ceiling_source = ceilings.get(prepared.device, traffic.kind)
    rate = traffic.flops / median / 1e9 if traffic.kind == "fma" else traffic.bytes / median / 1e9
    benchmark.extra_info.update({
        "gpgpu": 1, "timer": TIMER, "seed": SEED,
        "workload": prepared.cell.workload, "variant": prepared.cell.variant, "backend": prepared.cell.backend,
        "cell_key": prepared.cell.key(), "params": prepared.cell.p, "device": prepared.device.info.as_dict(),
        "traffic_kind": traffic.kind, "bytes_read": traffic.bytes_read, "bytes_written": traffic.bytes_written,
        "flops": traffic.flops,
        "gbps": traffic.bytes / median / 1e9, "gflops": traffic.flops / median / 1e9 if traffic.flops else None,
        "ceiling_gbps" if traffic.kind != "fma" else "ceiling_gflops": ceiling_rate,
        "ceiling_source": ceiling_source, "ceiling_cell": ceilings.cell(prepared.device, traffic.kind),
        "ceiling_fraction": rate / ceiling_rate if ceiling_rate else None,
        "check": after.as_dict(), "max_abs_err": after.max_abs_err, "tolerance": after.tolerance, "ok": after.ok,
    })
    if not after.ok:
        pytest.fail(f"{prepared.cell.key()}: verification failed after timing: {after.detail}")
