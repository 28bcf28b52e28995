"""conv2d: host-memory strategies on every kernel variant, the reference, the masks and the check
(clamping and mask-flip bugs fail, integer data exact). Every variant on every device against the
reference is tests/test_correctness.py."""

from __future__ import annotations

import secrets

import numpy as np
import pytest
from conftest import open_all

from gpgpu import backends
from gpgpu.harness.measure import MeasureConfig, measure
from gpgpu.workloads import get
from gpgpu.workloads.conv2d import correlate_reference, make_mask, split_errors, tolerance
from gpgpu.workloads.spec import Cell

CONV = get("conv2d")
SEED = secrets.randbits(32)
QUICK = MeasureConfig(warmup=0, min_samples=2, max_samples=3, budget_s=0.01, end_to_end_budget_s=0.0)
KERNEL_VARIANTS = ["direct", "local-tile", "image"]
HOST_MEMORY = ("pinned", "mapped", "zero-copy", "svm")


def params(mask: str, data: str, mask_memory: str | None, group: str | None, host_memory: str = "copy") -> dict:
    return {"size": 64, "mask": mask, "data": data, "host_memory": host_memory, "group": group,
            "mask_memory": mask_memory}


def host_memory_cases():
    """The non-copy host-memory strategies on every kernel variant: each runs where the device
    offers it and is skipped with the device's (or the image variant's) reason elsewhere."""
    for slug in open_all():
        backend = slug.split(":")[0]
        if backend not in backends.KERNEL_BACKENDS:
            continue
        for variant in CONV.backend_variants(backend):
            for strategy in HOST_MEMORY:
                yield pytest.param(slug, variant, params("sobel-x", "integer", "constant", "16x16", strategy),
                                   id=f"{slug}-{variant}-{strategy}")


def run_cell(slug: str, variant: str, p: dict) -> dict:
    state = {a: p[a] for a in CONV.variant_axes(variant)}
    cell = Cell("conv2d", variant, slug, tuple(state.items()))
    inputs = CONV.make_inputs(cell.p, np.random.default_rng(SEED))
    return measure(cell, CONV, open_all()[slug], inputs, CONV.reference(cell.p, inputs), QUICK)


def assert_verified(record: dict, p: dict) -> None:
    assert record["status"] == "verified", f"seed {SEED}: {record['status']}: {record['reason']}"
    assert record["check"]["ok"] and record["check_after"]["ok"]
    if p["data"] == "integer":
        assert record["check"]["max_abs_err"] == 0 and record["check_after"]["max_abs_err"] == 0


@pytest.mark.parametrize("slug, variant, p", list(host_memory_cases()))
def test_conv2d_host_memory(slug, variant, p):
    record = run_cell(slug, variant, p)
    strategy = p["host_memory"]
    offered = open_all()[slug].info.host_memory.get(strategy) is None
    if record["status"] == "skipped":
        # only the strategy itself may be the reason: unoffered, or an image upload (copy only)
        assert f"host_memory={strategy}" in record["reason"]
        assert not offered or variant == "image", record["reason"]
    else:
        assert offered, f"{strategy} ran on a device that does not offer it"
        assert_verified(record, p)


def test_every_kernel_backend_declares_every_variant():
    for backend in backends.KERNEL_BACKENDS:
        assert CONV.backend_variants(backend) == KERNEL_VARIANTS


def test_reference_is_a_clamped_correlation():
    """The vectorised reference against the definition, on a non-square image: correlation (no
    mask flip; sobel-x is antisymmetric, so a flip would negate it) and clamped indices."""
    rng = np.random.default_rng(3)
    image = rng.standard_normal((7, 9))
    for name in ("sobel-x", "random5"):
        mask = make_mask(name, False, rng)
        k = mask.shape[0]
        r = k // 2
        want = np.zeros(image.shape)
        for y in range(7):
            for x in range(9):
                want[y, x] = sum(mask[j, i] * image[min(max(y + j - r, 0), 6), min(max(x + i - r, 0), 8)]
                                 for j in range(k) for i in range(k))
        assert np.allclose(correlate_reference(image, mask), want, rtol=0, atol=1e-12)


def test_masks():
    rng = np.random.default_rng(5)
    assert make_mask("box5", False, rng).sum() == pytest.approx(1.0)
    assert np.array_equal(make_mask("box3", True, rng), np.ones((3, 3)))
    assert np.array_equal(make_mask("sobel-y", False, rng), make_mask("sobel-x", False, rng).T)
    assert make_mask("sobel-x", False, rng)[1].tolist() == [-2, 0, 2]
    normal = make_mask("random5", False, rng)
    integer = make_mask("random5", True, rng)
    assert normal.shape == (5, 5) and np.all(np.abs(normal) < 1)
    assert np.array_equal(integer, np.round(integer)) and np.abs(integer).max() <= 3
    again = np.random.default_rng(5)
    make_mask("box5", False, again)  # the same draws in the same order give the same masks
    assert np.array_equal(make_mask("random5", False, again), normal)


def bug_cell(mask: str, data: str = "normal") -> tuple[Cell, dict, dict]:
    cell = Cell("conv2d", "direct", "x:y", tuple(params(mask, data, "global", "16x16").items()))
    inputs = CONV.make_inputs(cell.p, np.random.default_rng(2))
    return cell, inputs, CONV.reference(cell.p, inputs)


def test_a_clamping_bug_fails_in_the_border_band():
    cell, inputs, ref = bug_cell("random5")
    r = 2
    zero_padded = np.pad(inputs["image"].astype(np.float64), r)  # zeros instead of the edge
    wrong = sum(inputs["mask64"][j, i] * zero_padded[j:j + 64, i:i + 64] for j in range(5) for i in range(5))
    check = CONV.check(cell, inputs, ref, {"image": wrong.astype(np.float32)})
    assert not check.ok
    assert check.max_abs_err > 1e3 * check.tolerance
    # the interior is right (to float32 rounding): the band alone carries the error
    inner, band = split_errors(np.abs(wrong.astype(np.float32) - ref["image"]), r)
    assert inner <= check.tolerance < band and f"border {band:.3g}" in check.detail
    # the correct float32 result passes the same check
    assert CONV.check(cell, inputs, ref, {"image": ref["image"].astype(np.float32)}).ok


def test_a_flipped_mask_fails():
    """convolve instead of correlate: with sobel-x the flip negates the response everywhere."""
    cell, inputs, ref = bug_cell("sobel-x")
    flipped = correlate_reference(inputs["image"], inputs["mask64"][::-1, ::-1])
    check = CONV.check(cell, inputs, ref, {"image": flipped.astype(np.float32)})
    inner, band = split_errors(np.abs(flipped.astype(np.float32) - ref["image"]), 1)
    assert not check.ok and inner > 1e3 * check.tolerance and band > 1e3 * check.tolerance


def test_integer_data_must_be_exact():
    cell, inputs, ref = bug_cell("random5", "integer")
    exact = ref["image"]
    # the premise: integer partial sums below 2^24, so every order of summation is exact
    assert np.array_equal(exact, np.round(exact))
    assert 15 * np.abs(inputs["mask64"]).sum() < 2**24
    assert CONV.check(cell, inputs, ref, {"image": exact.astype(np.float32)}).ok
    one_ulp = exact.astype(np.float32)
    one_ulp[10, 10] = np.nextafter(one_ulp[10, 10], np.float32(np.inf))
    check = CONV.check(cell, inputs, ref, {"image": one_ulp})
    assert not check.ok and check.tolerance == 0 and check.max_abs_err > 0
    # the same one-ulp slip is inside the float32 tolerance of the normal-data case
    normal_cell = Cell("conv2d", "direct", "x:y", tuple(params("random5", "normal", "global", "16x16").items()))
    assert CONV.check(normal_cell, inputs, ref, {"image": one_ulp}).ok
    assert tolerance(inputs["image"], inputs["mask"]) > 0


def test_nan_and_wrong_dtype_fail():
    cell, inputs, ref = bug_cell("box3")
    poisoned = ref["image"].astype(np.float32)
    poisoned[0, 0] = np.nan
    assert not CONV.check(cell, inputs, ref, {"image": poisoned}).ok
    assert not CONV.check(cell, inputs, ref, {"image": ref["image"]}).ok  # float64 is not the storage


def test_traffic_is_compulsory_with_2k2_flops():
    cell = Cell("conv2d", "direct", "x:y", tuple(params("random5", "normal", "global", "16x16").items()))
    traffic = CONV.traffic(cell)
    assert (traffic.bytes_read, traffic.bytes_written, traffic.flops) == (4 * 64**2, 4 * 64**2, 50 * 64**2)


def test_variant_by_mask_pivot_keeps_the_best_group():
    from gpgpu.readout.tables import declared_pivot_tables

    def cell(variant, mask, gbps, group):
        return {"workload": "conv2d", "variant": variant, "device": "opencl:x:y", "status": "verified",
                "reason": "", "params": {**params(mask, "normal", "global", group), "size": 256}, "gbps": gbps,
                "traffic_kind": "copy"}

    run = {"devices": {}, "cells": [cell("direct", "box3", 2.0, "16x16"), cell("direct", "box3", 3.0, "32x8"),
                                    cell("local-tile", "random5", 4.0, "16x16")]}
    text = "\n".join(declared_pivot_tables(run))  # conv2d declares its table pivot: mask
    assert "opencl:x:y: conv2d GB/s" in text and "mask=box3" in text and "mask=random5" in text
    direct = next(line for line in text.splitlines() if line.startswith("direct"))
    assert direct.split()[1:] == ["3"]  # the faster group wins; direct has no random5 cell


@pytest.mark.parametrize("slug", [s for s in open_all() if s.split(":")[0] in backends.KERNEL_BACKENDS])
def test_local_tile_with_a_group_as_wide_as_the_image(slug):
    """64 x 4 groups on a 64-wide image: the apron reaches past both edges of the one tile in a
    row. OpenCL and GLSL clamp every load; Warp's shifted window cannot fit and says so."""
    p = params("random5", "integer", "global", "64x4")
    record = run_cell(slug, "local-tile", p)
    if slug.startswith("warp:"):
        assert record["status"] == "skipped" and "does not fit in 64 x 64" in record["reason"]
    else:
        assert_verified(record, p)
