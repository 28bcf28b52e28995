"""Every blur variant on every available device against the float64 NumPy reference (clamp to
edge), interior and border checked apart; integer images with integer weights must be exact."""

from __future__ import annotations

import secrets

import numpy as np
import pytest
from conftest import open_all

from gpgpu.harness.measure import MeasureConfig, measure
from gpgpu.workloads import get
from gpgpu.workloads.blur import gaussian_weights, separable_reference
from gpgpu.workloads.spec import Cell

BLUR = get("blur")
SEED = secrets.randbits(32)
QUICK = MeasureConfig(warmup=0, min_samples=2, max_samples=3, budget_s=0.01, end_to_end_budget_s=0.0)


def cases():
    for slug in open_all():
        backend = slug.split(":")[0]
        for variant in BLUR.backend_variants(backend):
            kernel = not BLUR.variant(variant).baseline
            for radius in (1, 8):
                for data in ("normal", "integer"):
                    for weights in (("constant", "global", "compile-time") if kernel else (None,)):
                        for group in (("16x16", "32x8") if kernel else (None,)):
                            params = {"size": 64, "radius": radius, "data": data, "input": "random",
                                      "pixel": "r32f", "host_memory": "copy",
                                      "group": group, "weights": weights, "items_per_thread": 1, "strip_rows": 7}
                            yield pytest.param(slug, variant, params,
                                               id=f"{slug}-{variant}-r{radius}-{data}-{weights}-{group}")


def storage_and_items_cases():
    """RGBA float32 / uint8 storage and several pixels per work-item, on one group and weights mode."""
    for slug in open_all():
        backend = slug.split(":")[0]
        for variant in BLUR.backend_variants(backend):
            kernel = not BLUR.variant(variant).baseline
            for pixel, items in (("rgba32f", 1), ("rgba8", 1), ("r32f", 4), ("rgba8", 2)):
                if items > 1 and not kernel:
                    continue
                for radius in (1, 8):
                    params = {"size": 64, "radius": radius, "data": "normal", "input": "random", "pixel": pixel,
                              "host_memory": "copy", "group": "16x8" if kernel else None,
                              "weights": "global" if kernel else None, "items_per_thread": items,
                              "strip_rows": 16}
                    yield pytest.param(slug, variant, params, id=f"{slug}-{variant}-r{radius}-{pixel}-ipt{items}")


def run_cell(slug, variant, params):
    state = {a: params[a] for a in BLUR.variant_axes(variant)}
    cell = Cell("blur", variant, slug, tuple(state.items()))
    inputs = BLUR.make_inputs(cell.p, np.random.default_rng(SEED))
    return measure(cell, BLUR, open_all()[slug], inputs, BLUR.reference(cell.p, inputs), QUICK)


@pytest.mark.parametrize("slug, variant, params", list(cases()) + list(storage_and_items_cases()))
def test_blur_matches_numpy(slug, variant, params):
    record = run_cell(slug, variant, params)
    assert record["status"] in ("verified", "skipped"), f"seed {SEED}: {record['reason']}"
    if record["status"] == "skipped":
        assert record["reason"]
    else:
        assert record["check"]["ok"] and record["check_after"]["ok"]
        if params["data"] == "integer":
            assert record["check"]["max_abs_err"] == 0


def test_reference_is_clamp_to_edge_and_normalised():
    w = gaussian_weights(3)
    assert abs(w.sum() - 1) < 1e-15 and len(w) == 7
    flat = np.full((16, 16), 0.25, np.float32)
    assert np.allclose(separable_reference(flat, w), 0.25)  # clamping keeps a constant image
    step = np.zeros((8, 8), np.float32)
    step[:, 0] = 1.0
    blurred = separable_reference(step, w)
    # the left edge pixel sees itself repeated r times beyond the border, not zeros
    assert blurred[4, 0] > 0.5 > blurred[4, 3] > 0


def test_a_border_bug_fails_the_check():
    cell = Cell("blur", "separable-global", "x:y", (("size", 64), ("radius", 4), ("data", "normal"),
                                                    ("input", "random"), ("host_memory", "copy"), ("group", "16x16"),
                                                    ("weights", "global")))
    inputs = BLUR.make_inputs(cell.p, np.random.default_rng(2))
    ref = BLUR.reference(cell.p, inputs)
    zero_padded = np.pad(inputs["image"].astype(np.float64), 4)  # zeros instead of clamping
    r = 4
    rows = sum(inputs["weights64"][k] * zero_padded[:, k:k + 64] for k in range(9))[r:-r]
    cols = sum(inputs["weights64"][k] * np.pad(rows, ((r, r), (0, 0)))[k:k + 64] for k in range(9))
    check = BLUR.check(cell, inputs, ref, {"image": cols.astype(np.float32)})
    assert not check.ok and "interior" in check.detail
