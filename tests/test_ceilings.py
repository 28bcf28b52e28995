"""Ceilings a reader can trust: the roof at each cell's working set from the bandwidth curve,
above-roof cells flagged, ceilings from the fastest sample, the ceiling cache (hit, miss, age,
expiry), the timer cross-check, end-to-end below kernel, and clpeak's report parsed."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from conftest import open_all

from gpgpu.harness import ceiling_cache, measure, peers
from gpgpu.readout import ceilings, tables, timers
from gpgpu.workloads import ceiling
from gpgpu.workloads.spec import Cell

SLUG = "opencl:x:cpu"


def ceiling_cell(variant: str, ws: int, rate: float, min_rate: float | None = None) -> dict:
    n = ws // 4 // (2 if variant == "copy" else 1)
    moved = ws if variant == "read" else ws  # read: the set once; copy: its two buffers
    return {"workload": "ceiling", "variant": variant, "device": SLUG, "status": "verified", "reason": "",
            "params": {"n": n, "passes": 1}, "traffic_kind": variant, "bytes_read": moved if variant == "read" else ws // 2,
            "bytes_written": 0 if variant == "read" else ws // 2, "flops": 0, "gbps": rate,
            "median_s": moved / rate / 1e9, "min_s": moved / (min_rate or rate) / 1e9, "rel_noise": 0.01,
            "n_samples": 10, "detail": {"launch_shape": {"working_set_bytes": ws}}}


def workload_cell(ws: int, rate: float, kind: str = "read") -> dict:
    return {"workload": "reduce", "variant": "vec4", "device": SLUG, "status": "verified", "reason": "",
            "params": {"n": ws // 4}, "traffic_kind": kind, "bytes_read": ws, "bytes_written": 4, "gbps": rate,
            "median_s": 1e-3, "detail": {}}


def run_with(*cells) -> dict:
    return {"devices": {SLUG: {"hardware": "cpu:h", "timer": "opencl-profiling-event"}}, "cells": list(cells)}


CURVE = [ceiling_cell("read", 2**15, 300.0), ceiling_cell("read", 2**21, 150.0), ceiling_cell("read", 2**31, 25.0)]


def test_a_transfer_is_judged_by_its_cap_not_by_the_kernel_roof():
    """On llvmpipe a glBufferSubData (a host memcpy, 47 GB/s) sat far over the shader's copy roof
    (2 GB/s) and was flagged; a transfer's own cap judges it, and its zero_copy verdict flags it."""
    def transfer(rate: float, zero_copy: bool) -> dict:
        return {**workload_cell(2**21, rate, kind="copy"), "workload": "transfer", "variant": "bandwidth",
                "detail": {"launch_shape": {"cap": {"gbps": 30.0, "source": "host memcpy"}, "zero_copy": zero_copy}}}
    copies = [ceiling_cell("copy", 2**15, 3.0), ceiling_cell("copy", 2**31, 2.0)]
    real, none = ceilings.with_fractions(run_with(*copies, transfer(47.0, False), transfer(900.0, True)))[-2:]
    assert not real["above_roof"] and none["above_roof"] and none["doubt_roof"] == pytest.approx(60.0)
    assert real["roof"] == pytest.approx(60.0) and real["ceiling_fraction"] == pytest.approx(47.0 / 60.0)
    # a cap without a setup verdict (interop's image round trips): the rate against it, with caps.py's slack
    unjudged = {**transfer(70.0, False), "workload": "interop"}
    del unjudged["detail"]["launch_shape"]["zero_copy"]
    too_fast = {**unjudged, "gbps": 80.0}
    within, beyond = ceilings.with_fractions(run_with(*copies, unjudged, too_fast))[-2:]
    assert not within["above_roof"] and beyond["above_roof"]
    assert "doubt this figure" in tables.above_roof_note(beyond) and "no data crossed" in tables.above_roof_note(none)


def test_roof_is_the_curve_at_the_largest_working_set_not_above_the_cells():
    points = ceilings.ceiling_curves(run_with(*CURVE))[SLUG]["read"]
    assert [p["working_set_bytes"] for p in points] == [2**15, 2**21, 2**31]
    assert ceilings.roof_at(points, 2**14) == pytest.approx(300.0)  # below every point: the smallest
    assert ceilings.roof_at(points, 2**20) == pytest.approx(300.0)  # between L1 and L2: the L1 point bounds it
    assert ceilings.roof_at(points, 2**24) == pytest.approx(150.0)
    assert ceilings.roof_at(points, 2**33) == pytest.approx(25.0)
    assert ceilings.device_ceilings(run_with(*CURVE))[SLUG]["read"]["rate"] == pytest.approx(25.0)  # fixed: the largest


def test_past_the_last_level_cache_the_roof_is_the_fastest_memory_point():
    """Every set past the LLC streams from memory: it is judged against the fastest point past it,
    the larger fixed set included (on the H200 the 128 MiB curve point read 3.2 TB/s, the 1 GiB
    fixed read 4.29, and a 512 MiB reduce at 4.12 was flagged); within the LLC nothing changes."""
    points = [{"working_set_bytes": 2**15, "rate": 9000.0}, {"working_set_bytes": 2**27, "rate": 3200.0},
              {"working_set_bytes": 2**30, "rate": 4290.0}]
    llc = 60 * 2**20
    assert ceilings.roof_at(points, 2**29, llc) == pytest.approx(4290.0)
    assert ceilings.roof_at(points, 2**29) == pytest.approx(3200.0)  # no LLC known: the curve as before
    assert ceilings.roof_at(points, 2**20, llc) == pytest.approx(9000.0)
    run = {"devices": {"opencl:g": {"hardware": "gpu:g", "llc_bytes": 4 * 2**20},
                       "cupy:g": {"hardware": "gpu:g", "llc_bytes": llc}, "glsl:g": {"hardware": "gpu:g"},
                       "opencl:other": {"hardware": "gpu:other", "llc_bytes": 2**30}}}
    assert ceilings.hardware_llc(run, "gpu:g") == llc
    assert ceilings.hardware_llc({"devices": {"glsl:g": {"hardware": "gpu:g"}}}, "gpu:g") is None
    assert ceilings.hardware_llc({"devices": {"opencl:x": {"llc_bytes": 2**22}}}, "opencl:x") == 2**22


def test_a_cell_above_its_roof_is_flagged_and_one_in_cache_is_not():
    in_cache = workload_cell(2**16, 200.0)  # 16 KiB + 4 B: under the 300 GB/s L1 roof
    too_fast = workload_cell(2**28, 160.0)  # 256 MiB at 160 GB/s: over the 2 MiB point (150), the largest not above it
    got = {c["bytes_read"]: c for c in ceilings.with_fractions(run_with(*CURVE, in_cache, too_fast))
           if c["workload"] == "reduce"}
    assert not got[2**16]["above_roof"] and got[2**16]["roof"] == pytest.approx(300.0)
    assert got[2**28]["above_roof"] and got[2**28]["roof"] == pytest.approx(150.0)
    assert got[2**16]["ceiling_fraction"] == pytest.approx(200 / 300)


def test_a_ceiling_is_its_fastest_sample():
    peak = ceiling_cell("read", 2**31, rate=20.0, min_rate=25.0)
    assert ceilings.device_ceilings(run_with(peak))[SLUG]["read"]["rate"] == pytest.approx(25.0)


def test_ceiling_cache_hits_with_age_and_misses_when_expired_or_incomplete(tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    cells = [Cell("ceiling", "read", SLUG, (("n", 1024), ("passes", 1))),
             Cell("ceiling", "fma", SLUG, (("n", 64), ("local_size", 64)))]
    records = {c.key(): {"status": "verified", "samples": [1.0], "stats": {"median": 1.0}} for c in cells}
    assert ceiling_cache.cached_records("fp", cells) is None
    ceiling_cache.store("fp", records)
    hit = ceiling_cache.cached_records("fp", cells)
    assert hit and all(r["cached"]["age_s"] >= 0 and r["cached"]["measured_at"] for r in hit.values())
    assert ceiling_cache.cached_records("fp", cells + [Cell("ceiling", "copy", SLUG, (("n", 8),))]) is None
    later = ceiling_cache.load("fp")["measured_at_s"] + ceiling_cache.TTL_S + 1
    assert ceiling_cache.cached_records("fp", cells, now=later) is None
    assert ceiling_cache.cached_records("other-device", cells) is None
    failed = {k: {**r, "status": "failed"} for k, r in records.items()}
    ceiling_cache.store("fp2", failed)  # a failed ceiling is never kept
    assert ceiling_cache.cached_records("fp2", cells) is None


def test_timer_verdict_from_the_longest_cell_and_impossible_times():
    def timed(device_s, wall_s):
        return {**workload_cell(2**20, 1.0), "detail": {"timer_check": {"device_s": device_s, "wall_s": wall_s}}}

    good = timers.verdicts(run_with(timed(0.05, 0.0502), timed(0.001, 0.003)))[0]
    assert good.trusted and "ratio" in good.detail
    reads_zero = timers.verdicts(run_with(timed(0.02, 0.05)))[0]  # a timer reading 40% of the wall clock
    assert reads_zero.trusted is False
    impossible = timers.verdicts(run_with(timed(0.05, 0.05), timed(0.002, 0.001)))[0]
    assert impossible.impossible == 1 and impossible.trusted is False
    short = timers.verdicts(run_with(timed(0.001, 0.002)))[0]
    assert short.trusted is None


def test_end_to_end_below_kernel_is_named():
    assert measure.end_to_end_below_kernel(1e-3, 2e-3) == ""
    assert "below the kernel" in measure.end_to_end_below_kernel(1e-3, 0.5e-3)


CLPEAK = """
Platform: Portable Computing Language
  Device: pthread-Intel(R) Xeon(R) Processor
    Driver version  : 3.0-rc2 (Linux x64)
    Compute units   : 2

    Global memory bandwidth (GBPS)
      float   : 18.63
      float4  : 25.36
      float8  : 26.23

    Single-precision compute (GFLOPS)
      float   : 2.18
      float16 : 28.93
"""


def test_clpeak_report_parses_to_the_best_width():
    (device,) = peers.parse(CLPEAK)
    assert device["platform"] == "Portable Computing Language" and device["device"].startswith("pthread")
    assert device["read_gbps"] == 26.23 and device["fma_gflops"] == 28.93
    assert device["read_gbps_widths"]["float4"] == 25.36


def test_clpeaks_vendors_folder_keeps_each_icds_library_loadable(tmp_path):
    """The wheel's ICD names a library beside it (made absolute for clpeak); Debian's names a
    bare soname in the loader's search path (kept bare: it was dropped, and clpeak saw no PoCL)."""
    wheel = tmp_path / "wheel"
    wheel.mkdir()
    (wheel / "libpocl-abc.so").write_bytes(b"")
    assert peers.icd_library(wheel, "libpocl-abc.so") == str(wheel / "libpocl-abc.so")
    assert peers.icd_library(Path("/etc/OpenCL/vendors"), "libpocl.so.2.10.0") == "libpocl.so.2.10.0"
    assert peers.icd_library(wheel, "sub/libmissing.so") is None


@pytest.mark.skipif(peers.clpeak_available() is not None, reason=str(peers.clpeak_available()))
def test_clpeak_measures_every_opencl_device_the_suite_can_build_on(tmp_path, monkeypatch):
    """Live: clpeak, through the vendors folder made for it, reports each OpenCL device the suite
    lists, and its figures land in the ceiling cache (Debian's PoCL was invisible to it)."""
    from gpgpu.harness import runner

    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    opencl = [d for d in runner.available_devices(runner.discover()) if d["backend"] == "opencl"]
    if not opencl:
        pytest.skip("no OpenCL device builds here (gpgpu devices says why)")
    measured = peers.measure_clpeak(opencl)
    for device in opencl:
        figures = measured[device["slug"]]
        assert figures["read_gbps"] > 0 and figures["fma_gflops"] > 0
        assert ceiling_cache.peers(device["fingerprint"])["clpeak"]["fma_gflops"] == figures["fma_gflops"]


def test_curve_cells_stay_exact_and_stream_enough_per_launch():
    from gpgpu.backends.base import DeviceInfo

    info = DeviceInfo(slug=SLUG, backend="opencl", name="d", vendor="v", kind="cpu", llc_bytes=2**22,
                      max_alloc_bytes=2**34)
    curve = [c for c in ceiling.cells_for(info) if c.variant == "read" and c.p["passes"] > 1]
    assert curve, "the bandwidth curve has points below the fixed working set"
    for cell in curve:
        p = cell.p
        assert p["items_per_thread"] * p["vector_width"] * p["passes"] <= 2**22  # exact float32 partials
        assert 4 * p["n"] * p["passes"] >= min(ceiling.CURVE_BYTES, 2**22 * 4)
    fma = [c for c in ceiling.cells_for(info) if c.variant == "fma"]
    x = np.ones(8, np.float32)
    want = ceiling.fma_reference(x, 2, 4)
    assert want.shape == (8,) and np.allclose(want, want[0])
    assert {c.p["vector_width"] for c in fma} >= {16}


def test_a_gpus_small_sets_are_read_by_enough_work_groups_to_fill_it():
    """On a GPU a 32 KiB set covered once is two work-groups (173 GB/s on an H100, far below its
    L1s): every curve launch there holds CURVE_FILL work-items, replicas of the set's grid, and
    still streams its bytes with exact partials; a CPU's curve keeps one replica."""
    from gpgpu.backends.base import DeviceInfo

    gpu = DeviceInfo(slug="opencl:nvidia:h100", backend="opencl", name="H100", vendor="NVIDIA", kind="gpu",
                     llc_bytes=50 * 2**20, max_alloc_bytes=2**34, global_mem_bytes=80 * 2**30)
    curve = [c for c in ceiling.cells_for(gpu) if c.variant in ("read", "copy") and c.p["passes"] * c.p["replicas"] > 1]
    assert {ceiling.working_set_of(c) for c in curve} >= {2**15, 2**18}
    for cell in curve:
        p = cell.p
        assert ceiling.stream_groups(cell) * p["local_size"] >= ceiling.CURVE_FILL["gpu"], cell.key()
        assert ceiling.stream_groups(cell) == ceiling.set_groups(cell) * p["replicas"]
        assert p["items_per_thread"] * p["vector_width"] * p["passes"] <= 2**22
        assert ceiling.WORKLOAD.traffic(cell).bytes_read >= 4 * p["n"] * p["replicas"] * p["passes"] // 2
    cpu = DeviceInfo(slug=SLUG, backend="opencl", name="d", vendor="v", kind="cpu", llc_bytes=2**22,
                     max_alloc_bytes=2**34)
    assert {c.p.get("replicas", 1) for c in ceiling.cells_for(cpu) if c.variant != "fma"} == {1}


def test_a_gpus_fixed_ceilings_stream_a_gibibyte_a_launch_and_a_cpus_one_pass():
    """One launch over the H200's 256 MiB set read 3.95 TB/s where the reduce read 4.33 over 1 GiB:
    a GPU's fixed set is at least 1 GiB, read in one pass (passes over a smaller set read 12 TB/s,
    the caches serving each work-item's re-reads); a CPU's keeps its 256 MiB floor, one pass."""
    from gpgpu.backends.base import DeviceInfo

    gpu = DeviceInfo(slug="opencl:nvidia:h200", backend="opencl", name="H200", vendor="NVIDIA", kind="gpu",
                     llc_bytes=50 * 2**20, max_alloc_bytes=2**34, global_mem_bytes=140 * 2**30)
    assert ceiling.working_set_bytes(gpu) == (2**30, "1024 MiB floor")
    fixed = [c for c in ceiling.cells_for(gpu) if c.variant in ("read", "copy") and ceiling.working_set_of(c) == 2**30]
    assert len(fixed) == 2 * len(ceiling.SHAPES["gpu"])
    for cell in fixed:
        assert ceiling.WORKLOAD.traffic(cell).bytes_read >= 2**30 // (2 if cell.variant == "copy" else 1), cell.key()
        assert cell.p["passes"] == 1
    cpu = DeviceInfo(slug=SLUG, backend="opencl", name="d", vendor="v", kind="cpu", llc_bytes=2**22,
                     max_alloc_bytes=2**34)
    nbytes, _ = ceiling.working_set_bytes(cpu)
    assert {c.p["passes"] for c in ceiling.cells_for(cpu)
            if c.variant in ("read", "copy") and ceiling.working_set_of(c) == nbytes} == {1}


def test_a_read_after_a_copy_of_the_same_set_gets_its_own_reference():
    """On the H200 the curve's 128 MiB read failed its exact sum after the fixed copy of the same
    n with 4 passes: the inputs' cache handed it the copy's reference (4 passes' total). A read's
    total depends on its passes and replicas, so they key the reference too."""
    from gpgpu.harness.worker import InputCache

    def stream(variant, passes):
        return Cell("ceiling", variant, SLUG, (("n", 2**12), ("passes", passes), ("replicas", 1), ("local_size", 64),
                                               ("items_per_thread", 4), ("access", "strided"), ("vector_width", 4)))

    cache = InputCache(1)
    copy, read = stream("copy", 4), stream("read", 1)
    _, copy_reference, _ = cache.get(ceiling.WORKLOAD, copy)
    inputs, read_reference, _ = cache.get(ceiling.WORKLOAD, read)
    assert read_reference["total"] == float(inputs["x"].sum(dtype=np.float64))
    assert copy_reference["total"] == 4 * read_reference["total"]


@pytest.mark.parametrize("slug", [s for s in open_all() if s.split(":")[0] in ("opencl", "glsl", "warp")])
def test_replicas_read_and_copy_the_whole_set_each(slug):
    """replicas = 3 of a 64 KiB set: the read's partials sum to three times the set (exact
    integers), the copy is the set bit for bit; a kernel that read only its own third fails."""
    from gpgpu.harness.measure import MeasureConfig, measure

    device = open_all()[slug]
    width = 16 if slug.startswith("opencl") else 4
    for variant in ("read", "copy"):
        cell = Cell("ceiling", variant, slug, (("n", 2**14), ("passes", 2), ("replicas", 3), ("local_size", 16),
                                               ("items_per_thread", 8), ("access", "contiguous"),
                                               ("vector_width", width)))
        inputs = ceiling.WORKLOAD.make_inputs(cell.p, np.random.default_rng(3))
        reference = ceiling.WORKLOAD.reference(cell.p, inputs)
        got = measure(cell, ceiling.WORKLOAD, device, inputs, reference,
                      MeasureConfig(warmup=0, min_samples=2, max_samples=2, budget_s=0.01, end_to_end_budget_s=0))
        assert got["status"] == "verified", f"{cell.key()}: {got['status']}: {got['reason']}"
        if variant == "read":
            assert reference["total"] == 6 * float(inputs["x"].astype(np.float64).sum())


def test_a_cell_above_the_roof_of_its_hardware_names_that_roof_when_its_backend_has_none():
    """A baseline cell (numpy) has no ceiling of its own backend: it is judged against the best roof
    of its hardware, and the table prints that roof (it printed None and crashed `gpgpu show`)."""
    from gpgpu.readout import tables

    baseline = {**workload_cell(2**31, 40.0), "device": "numpy:cpu", "workload": "reduce", "variant": "library"}
    run = {**run_with(*CURVE, baseline), "specs": {}}
    run["devices"]["numpy:cpu"] = {"hardware": "cpu:h", "timer": "wall"}
    got = [c for c in ceilings.with_fractions(run) if c["device"] == "numpy:cpu"][0]
    assert got["roof"] is None and got["above_roof"] and got["doubt_roof"] == pytest.approx(25.0)
    assert "above its roof of 25: doubt this figure" in tables.cells_table(run)
