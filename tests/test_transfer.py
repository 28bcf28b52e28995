"""The transfer workload: every strategy the devices here offer delivers the words bit-exact at small
and odd sizes, skips carry the device's reason, a figure above its cap is flagged zero-copy, and the
overlap variant measures both schedules."""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import open_all

from gpgpu import workloads
from gpgpu.errors import Skip
from gpgpu.harness.measure import run_and_check
from gpgpu.workloads.shared.caps import Cap, judge
from gpgpu.workloads.spec import Cell
from gpgpu.workloads.transfer import HOST_MEMORY_NAME, pattern_words
from gpgpu.workloads.transfer.curves import transfer_curves

W = workloads.get("transfer")
SIZES = (4096, 4096 + 64, 2**20)
KERNEL_BACKENDS = ("opencl", "glsl", "warp")


def device_slugs(backends=KERNEL_BACKENDS) -> list[str]:
    return [s for s in open_all() if s.split(":")[0] in backends]


def cell_for(slug: str, variant: str, **params) -> Cell:
    return Cell("transfer", variant, slug, tuple(W.params_for(variant, params).items()))


def inputs_for(nbytes: int) -> dict:
    return W.make_inputs({"bytes": nbytes}, np.random.default_rng(nbytes))


def setup_or_skip(cell: Cell, device, inputs: dict):
    """The Launch, or the Skip's reason (a strategy the device lacks)."""
    try:
        return W.setup_for(cell.variant, cell.backend)(cell, device, inputs), None
    except Skip as skip:
        return None, skip.reason


@pytest.mark.parametrize("slug", device_slugs())
def test_every_offered_strategy_round_trips_bit_exact(devices, slug):
    device, verified = devices[slug], 0
    for nbytes in SIZES:
        inputs = inputs_for(nbytes)
        for strategy in W.axes["strategy"].choices:
            for direction in ("upload", "download"):
                for blocking in ("yes", "no"):
                    cell = cell_for(slug, "bandwidth", bytes=nbytes, strategy=strategy, direction=direction,
                                    blocking=blocking)
                    launch, reason = setup_or_skip(cell, device, inputs)
                    if launch is None:
                        assert reason, cell.key()
                        continue
                    check = run_and_check(cell, W, device, launch, inputs, {})
                    assert check.ok, f"{cell.key()}: {check.detail}"
                    shape = launch.launch_shape
                    assert shape["bytes"] == nbytes and shape["cap"]["gbps"] > 0 and shape["probe"]["payload_gbps"] > 0
                    verified += 1
    assert verified >= len(SIZES) * 2  # pageable up and down at least, everywhere


@pytest.mark.parametrize("slug", device_slugs())
def test_skips_carry_the_devices_own_reason(devices, slug):
    device, inputs = devices[slug], inputs_for(4096)
    lacking = {s: device.info.host_memory.get(name) for s, name in HOST_MEMORY_NAME.items()}
    lacking = {s: why for s, why in lacking.items() if why}
    assert lacking, f"{slug} lacks none of {list(HOST_MEMORY_NAME)}: nothing to check"
    for strategy, why in lacking.items():
        _, reason = setup_or_skip(cell_for(slug, "bandwidth", bytes=4096, strategy=strategy), device, inputs)
        assert reason == f"strategy={strategy}: {why}"


def test_a_figure_above_its_cap_is_zero_copy():
    cap = Cap(64.0, "stated PCIe 5.0 x16")
    assert judge(2**26, 2**26 / 50e9, cap).zero_copy is False  # 50 GB/s over a 64 GB/s link: a transfer
    above = judge(2**26, 1e-5, cap)  # 6.7 TB/s: nothing crossed
    assert above.zero_copy and above.ratio > 100 and math.isclose(above.payload_gbps, 2**26 / 1e-5 / 1e9)
    assert judge(2**20, 2**20 / 70e9, 64.0).zero_copy is False  # within the slack: a noisy cap, not zero-copy


def test_curves_flag_the_stored_median_against_the_stored_cap():
    def cell(strategy, median):
        shape = {"cap": {"gbps": 10.0, "source": "host memcpy"}, "moves_data": strategy == "pageable",
                 "working_set_bytes": 2**21}
        return {"workload": "transfer", "variant": "bandwidth", "device": "opencl:x", "status": "verified",
                "params": {"bytes": 2**20, "strategy": strategy, "direction": "upload", "blocking": "yes"},
                "median_s": median, "gbps": 2 * 2**20 / median / 1e9, "detail": {"launch_shape": shape}}
    copy_ceiling = {"workload": "ceiling", "variant": "copy", "device": "opencl:x", "status": "verified",
                    "min_s": 1e-3, "bytes_read": 2**24, "bytes_written": 2**24,
                    "detail": {"launch_shape": {"working_set_bytes": 2**21}}}
    run = {"devices": {"opencl:x": {"kind": "cpu"}},
           "cells": [cell("pageable", 2**20 / 5e9), cell("zero-copy", 1e-6), copy_ceiling]}
    curves = transfer_curves(run)["opencl:x"]
    points = {line["strategy"]: line["points"][0] for line in curves["lines"]}
    assert points["zero-copy"]["zero_copy"] and not points["pageable"]["zero_copy"]
    assert math.isclose(points["pageable"]["payload_gbps"], 5.0)
    assert math.isclose(points["pageable"]["copy_roof_gbps"], 2**24 / 1e-3 / 1e9)


@pytest.mark.parametrize("slug", device_slugs())
def test_overlap_measures_both_schedules_and_the_data_is_right(devices, slug):
    device, inputs = devices[slug], inputs_for(2**20 + 64)
    measured = 0
    for schedule in ("overlapped", "out-of-order"):
        cell = cell_for(slug, "overlap", bytes=2**20 + 64, schedule=schedule, chunks=4)
        launch, reason = setup_or_skip(cell, device, inputs)
        if launch is None:
            assert reason
            continue
        check = run_and_check(cell, W, device, launch, inputs, {})
        assert check.ok, f"{cell.key()}: {check.detail}"
        shape = launch.launch_shape
        assert shape["serial_s"] > 0 and shape["overlapped_s"] > 0
        assert math.isclose(shape["overlap_ratio"], shape["overlapped_s"] / shape["serial_s"])
        measured += 1
    serial = cell_for(slug, "overlap", bytes=2**20 + 64, schedule="serial", chunks=4)
    launch, _ = setup_or_skip(serial, device, inputs)
    assert run_and_check(serial, W, device, launch, inputs, {}).ok
    assert launch.launch_shape["overlap_ratio"] == 1.0
    if slug.startswith("opencl"):
        assert measured == 2  # three queues and the out-of-order queue, both on PoCL


@pytest.mark.parametrize("slug", device_slugs())
def test_unified_memory_touches_deliver_the_words(devices, slug):
    device, inputs = devices[slug], inputs_for(4096 + 64)
    for touch in W.axes["touch"].choices:
        cell = cell_for(slug, "unified", bytes=4096 + 64, touch=touch)
        launch, reason = setup_or_skip(cell, device, inputs)
        if launch is None:
            assert reason and not (slug.startswith("opencl") and device.info.features.get("svm_fine"))
            continue
        assert launch.reset is not None  # a fresh allocation before every timed touch
        assert run_and_check(cell, W, device, launch, inputs, {}).ok, cell.key()


def test_the_host_copy_baseline_and_a_wrong_word_fails():
    device = open_all()["numpy:cpu"]
    inputs = inputs_for(4096 + 64)
    cell = cell_for("numpy:cpu", "library", bytes=4096 + 64)
    launch, _ = setup_or_skip(cell, device, inputs)
    assert run_and_check(cell, W, device, launch, inputs, {}).ok
    wrong = inputs["x"].copy()
    wrong[17] ^= 1
    check = W.check(cell, inputs, {}, {"data": wrong})
    assert not check.ok and "first at byte 68" in check.detail


def test_pattern_is_a_bijection_of_the_index_and_sizes_are_words():
    words = pattern_words(2**16, seed=7)
    assert np.unique(words).size == words.size and words.ctypes.data % 64 == 0
    assert np.array_equal(pattern_words(10, 7, first=5), words[5:15])
    assert "4-byte words" in W.invalid(cell_for("numpy:cpu", "library", bytes=4098))


def test_a_host_timed_move_is_timed_by_the_wall_clock():
    """GL_TIME_ELAPSED does not see the host's part of an upload (on the H100 uploads read up to
    52 TB/s): a host-timed move is timed by the wall clock around it and a synchronize."""
    import time as clock
    import types

    from gpgpu.harness.measure import launch_clock
    from gpgpu.workloads.spec import Launch
    from gpgpu.workloads.transfer.launch import Move, best_time

    def blind_timer(run):  # a device timer that sees none of the host's work
        run()
        return 0.0

    device = types.SimpleNamespace(time=blind_timer, synchronize=lambda: None)
    move = Move(run=lambda: clock.sleep(0.003), arrived=lambda: None, calls="a host copy")
    assert best_time(device, move) == 0.0
    assert best_time(device, move, host_timed=True) >= 0.003
    assert launch_clock(device, Launch(run=move.run, outputs=dict))(move.run) == 0.0
    assert launch_clock(device, Launch(run=move.run, outputs=dict, host_timed=True))(move.run) >= 0.003
