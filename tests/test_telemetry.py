"""NVML telemetry around each timed cell (harness/telemetry.py), against a fake pynvml: no GPU here,
so the fake plays a driver whose clocks, power and energy counter the tests script."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from gpgpu import backends
from gpgpu.backends.base import DeviceInfo
from gpgpu.harness import telemetry
from gpgpu.harness.measure import MeasureConfig, measure, warm_clocks
from gpgpu.harness.results import Results, RunRef, load
from gpgpu.readout import tables
from gpgpu.workloads import get
from gpgpu.workloads.spec import Cell

H100 = DeviceInfo(slug="opencl:nvidia:h100", backend="opencl", name="NVIDIA H100 80GB HBM3", vendor="NVIDIA",
                  kind="gpu")


class FakeNVML:
    """The few pynvml calls telemetry makes. `sm_clocks` cycles through the given readings."""

    NVML_CLOCK_SM, NVML_CLOCK_MEM, NVML_TEMPERATURE_GPU = 1, 2, 0

    def __init__(self, sm_clocks=(1980,), gpus=1, energy=True, fail_init=False):
        self.sm = itertools.cycle(sm_clocks)
        self.gpus, self.energy, self.fail_init = gpus, energy, fail_init
        self.millijoules = 1_000_000

    def nvmlInit(self):
        if self.fail_init:
            raise RuntimeError("NVML Shared Library Not Found")

    def nvmlDeviceGetCount(self):
        return self.gpus

    def nvmlDeviceGetHandleByIndex(self, i):
        return ("gpu", i)

    def nvmlDeviceGetHandleByPciBusId(self, bus):
        if bus.endswith(".6"):  # an address no GPU has
            raise RuntimeError("Not Found")
        return ("bus", bus)

    def nvmlDeviceGetMaxClockInfo(self, h, which):
        return {self.NVML_CLOCK_SM: 1980, self.NVML_CLOCK_MEM: 2619}[which]

    def nvmlDeviceGetClockInfo(self, h, which):
        return next(self.sm) if which == self.NVML_CLOCK_SM else 2619

    def nvmlDeviceGetPowerUsage(self, h):
        return 350_000  # mW

    def nvmlDeviceGetTemperature(self, h, which):
        return 61

    def nvmlDeviceGetTotalEnergyConsumption(self, h):
        if not self.energy:
            raise RuntimeError("Not Supported")
        self.millijoules += 500  # half a joule between readings
        return self.millijoules


def test_only_nvidia_gpus_are_watched_and_each_refusal_says_why():
    cpu = DeviceInfo(slug="opencl:pocl:cpu", backend="opencl", name="cpu", vendor="GenuineIntel", kind="cpu")
    assert telemetry.sampler_for(cpu, FakeNVML()) == (None, "not an NVIDIA GPU")
    sampler, why = telemetry.sampler_for(H100, FakeNVML(gpus=2))
    assert sampler is None and "NVML sees 2 GPUs" in why and "no PCI bus id" in why
    sampler, why = telemetry.sampler_for(H100, FakeNVML(fail_init=True))
    assert sampler is None and why == "NVML: RuntimeError: NVML Shared Library Not Found"
    with_bus = DeviceInfo(**{**H100.__dict__, "features": {"pci_bus_id": "0000:19:00.0"}})
    sampler, why = telemetry.sampler_for(with_bus, FakeNVML(gpus=2))
    assert why == "" and sampler.handle == ("bus", "0000:19:00.0")


def test_an_address_nvml_does_not_know_falls_back_to_the_only_gpu_and_else_says_so():
    misread = DeviceInfo(**{**H100.__dict__, "features": {"pci_bus_id": "00000000:00:00.6"}})
    sampler, why = telemetry.sampler_for(misread, FakeNVML(gpus=1))
    assert why == "" and sampler.handle == ("gpu", 0)
    sampler, why = telemetry.sampler_for(misread, FakeNVML(gpus=2))
    assert sampler is None and why == "NVML knows no GPU at 00000000:00:00.6 (RuntimeError: Not Found)"


def test_a_window_whose_clock_fell_below_three_quarters_is_throttled():
    sampler, _ = telemetry.sampler_for(H100, FakeNVML(sm_clocks=(1980, 1400)))
    with sampler.window() as window:
        pass
    got = window.summary(launches=10)
    assert got["sm_mhz"]["min"] == 1400 and got["sm_max_mhz"] == 1980 and got["mem_mhz"]["max"] == 2619
    assert got["throttled"] == "SM clock fell to 1400 MHz while timed, below 75% of its 1980 MHz maximum"
    assert got["power_w"]["median"] == 350 and got["temperature_c"]["max"] == 61
    assert got["energy_j"] == pytest.approx(0.5) and got["energy_per_launch_j"] == pytest.approx(0.05)


def test_full_clocks_are_not_throttled_and_a_missing_energy_counter_is_said():
    sampler, _ = telemetry.sampler_for(H100, FakeNVML(sm_clocks=(1980, 1755), energy=False))
    with sampler.window() as window:
        pass
    got = window.summary(launches=4)
    assert got["throttled"] == ""  # 1755 is 89 % of 1980
    assert got["energy_j"] is None and got["energy_per_launch_j"] is None
    assert got["energy_note"] == "the driver gives no total-energy counter for this GPU"


def test_a_measured_cell_keeps_its_telemetry_and_the_tables_mark_it_throttled(tmp_path):
    """Through measure() and the database into the tables, on the numpy device with a fake GPU
    sampler (the harness passes the sampler it made for the worker's device)."""
    if backends.availability("numpy") is not None:
        pytest.skip(backends.availability("numpy"))
    device = backends.module("numpy").open_devices()[0]
    spec = get("reduce")
    params = {a: spec.axes[a].default[0] for a in spec.variant_axes("library")}
    params.update(n=4096, op="sum")
    cell = Cell("reduce", "library", device.info.slug, tuple(params.items()))
    inputs = spec.make_inputs(cell.p, np.random.default_rng(1))
    # the warm-up reads 990, launches a batch and reads 1980; the window then sees both, however few
    # samples its thread takes
    sampler, _ = telemetry.sampler_for(H100, FakeNVML(sm_clocks=(990, 1980)))
    config = MeasureConfig(warmup=1, min_samples=3, max_samples=5, budget_s=0.01, end_to_end_budget_s=0.0)
    record = measure(cell, spec, device, inputs, spec.reference(cell.p, inputs), config, sampler)
    assert record["status"] == "verified", record.get("reason")
    assert record["telemetry"]["throttled"].startswith("SM clock fell to 990 MHz")
    assert record["telemetry"]["clock_warmup"]["sm_mhz_before"] == 990  # then 1980: one batch
    assert record["telemetry"]["samples"] >= 2

    db = Results(tmp_path / "t.sqlite")
    run_id = db.start_run("test", 1, {}, {})
    db.add_device(run_id, device.info.as_dict())
    db.add_cell(run_id, cell, record, spec.traffic(cell))
    db.finish_run(run_id, "complete")
    run = load(RunRef(tmp_path / "t.sqlite", run_id))
    assert "(throttled: SM clock fell to 990 MHz" in tables.cells_table(run)
    table = tables.telemetry_table(run)
    assert "clocks and power while timed (NVML)" in table and "990-1980 of 1980" in table


class CountingLaunch:
    """The two things warm_clocks touches on a Launch: run and reset."""

    def __init__(self):
        self.runs = 0
        self.reset = None

    def run(self):
        self.runs += 1


class NoDevice:
    def synchronize(self):
        pass


def test_a_down_clocked_gpu_is_launched_until_its_clock_is_up_and_it_is_said():
    sampler, _ = telemetry.sampler_for(H100, FakeNVML(sm_clocks=(345, 345, 1980)))
    launch = CountingLaunch()
    got = warm_clocks(NoDevice(), launch, sampler, limit_s=5.0)
    assert launch.runs == 16 and got["launches"] == 16  # two batches of 8: 345, 345, then 1980
    assert got["sm_mhz_before"] == 345 and got["sm_mhz_after"] == 1980


def test_a_clock_that_stays_down_stops_the_warm_up_at_its_limit():
    sampler, _ = telemetry.sampler_for(H100, FakeNVML(sm_clocks=(345,)))
    got = warm_clocks(NoDevice(), CountingLaunch(), sampler, limit_s=0.02)
    assert got["sm_mhz_after"] == 345 and got["seconds"] >= 0.02 and got["launches"] >= 8


def test_a_gpu_at_full_clock_gets_no_warm_up():
    sampler, _ = telemetry.sampler_for(H100, FakeNVML(sm_clocks=(1980,)))
    launch = CountingLaunch()
    assert warm_clocks(NoDevice(), launch, sampler, limit_s=5.0) is None and launch.runs == 0
