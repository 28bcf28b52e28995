"""softmax beyond the generated correctness cells: every variant and mapping on every device at odd
shapes and on each data kind (large logits past exp's overflow, extremes), rows summing to 1, the
online and three-pass results agreeing within their bounds, the harness path (verify, time, verify),
the check rejecting wrong results, and the geometry's chains and loop-limit skips."""

from __future__ import annotations

import secrets

import numpy as np
import pytest
from conftest import open_all

from gpgpu import backends
from gpgpu.errors import Skip
from gpgpu.harness.measure import MeasureConfig, measure
from gpgpu.workloads import get
from gpgpu.workloads.softmax import FLOOR, Bound, check_rows
from gpgpu.workloads.softmax import geometry
from gpgpu.workloads.spec import Cell

SOFTMAX = get("softmax")
SEED = secrets.randbits(32)
QUICK = MeasureConfig(warmup=0, min_samples=2, max_samples=3, budget_s=0.01, end_to_end_budget_s=0.0)
KERNEL_VARIANTS = ("three-pass", "online")
MAPPINGS = ("group", "item")
SHAPES = [(5, 1), (7, 17), (3, 1000)]  # one column; fewer columns than a group; many, not a multiple
DATA = ("normal", "large", "extreme")


def slugs(kernel: bool) -> list[str]:
    wanted = backends.KERNEL_BACKENDS if kernel else ("numpy", "jax", "cupy")
    return [s for s in open_all() if s.split(":")[0] in wanted]


def cell(slug: str, variant: str, **params) -> Cell:
    values = {a: params.get(a, SOFTMAX.axes[a].default[0]) for a in SOFTMAX.variant_axes(variant)}
    return Cell("softmax", variant, slug, tuple(values.items()))


def inputs_for(c: Cell) -> dict:
    return SOFTMAX.make_inputs(c.p, np.random.default_rng(SEED))


def run_once(c: Cell, inputs: dict) -> tuple[dict, dict]:
    """Set up, run once, return (outputs, check_context); a Skip propagates."""
    device = open_all()[c.device]
    launch = SOFTMAX.setup_for(c.variant, c.backend)(c, device, inputs)
    launch.run()
    device.synchronize()
    return launch.outputs(), launch.check_context


def kernel_cases():
    for slug in slugs(kernel=True):
        for variant in KERNEL_VARIANTS:
            for mapping in MAPPINGS:
                yield pytest.param(slug, variant, mapping, id=f"{slug}-{variant}-{mapping}")


def every_case():
    yield from kernel_cases()
    for slug in slugs(kernel=False):
        yield pytest.param(slug, "library", "group", id=f"{slug}-library")


def assert_verified(c: Cell, inputs: dict, outputs: dict, context: dict) -> None:
    check = SOFTMAX.check(c, inputs, SOFTMAX.reference(c.p, inputs), outputs, context)
    assert check.ok, f"seed {SEED}: {c.key()}: {check.detail}"


# ---- every variant, shape and data kind against the float64 reference ----------------------------
@pytest.mark.parametrize("slug, variant, mapping", every_case())
def test_odd_shapes_and_every_data_kind_match_float64(slug, variant, mapping):
    for rows, cols in SHAPES:
        for data in DATA:
            c = cell(slug, variant, rows=rows, cols=cols, data=data, local_size=64, mapping=mapping)
            inputs = inputs_for(c)
            outputs, context = run_once(c, inputs)
            assert np.all(np.isfinite(outputs["y"])), f"seed {SEED}: {c.key()}: inf or NaN"
            assert_verified(c, inputs, outputs, context)


@pytest.mark.parametrize("slug, variant, mapping", kernel_cases())
def test_a_group_size_that_is_no_power_of_two(slug, variant, mapping):
    """local_size 48: the merge tree spans 64 slots with 16 of them empty."""
    c = cell(slug, variant, rows=6, cols=1000, local_size=48, mapping=mapping)
    inputs = inputs_for(c)
    outputs, context = run_once(c, inputs)
    assert_verified(c, inputs, outputs, context)


@pytest.mark.parametrize("slug, variant, mapping", every_case())
def test_large_logits_stay_finite_and_rows_sum_to_one(slug, variant, mapping):
    c = cell(slug, variant, rows=9, cols=1000, data="large", local_size=64, mapping=mapping)
    inputs = inputs_for(c)
    with np.errstate(over="ignore"):
        assert np.isinf(np.exp(inputs["x"][inputs["x"][:, 0] > 0])).all(), "large logits must overflow a naive exp"
    outputs, context = run_once(c, inputs)
    y = outputs["y"].astype(np.float64)
    assert np.all(np.isfinite(y)) and np.all(y >= 0)
    reference = SOFTMAX.reference(c.p, inputs)
    tolerance = Bound.of(c.p["cols"], context).tolerance(reference["y"].astype(np.float64),
                                                         inputs["x"] - reference["row_max"][:, None],
                                                         reference["weight"])
    assert np.all(np.abs(y.sum(axis=1) - 1.0) <= tolerance.sum(axis=1)), f"seed {SEED}: row sums"
    assert_verified(c, inputs, outputs, context)


@pytest.mark.parametrize("slug", slugs(kernel=True))
@pytest.mark.parametrize("mapping", MAPPINGS)
def test_online_and_three_pass_agree_within_their_bounds(slug, mapping):
    got, bounds = {}, {}
    for variant in KERNEL_VARIANTS:
        c = cell(slug, variant, rows=8, cols=1000, data="large", local_size=64, mapping=mapping)
        inputs = inputs_for(c)
        outputs, context = run_once(c, inputs)
        reference = SOFTMAX.reference(c.p, inputs)
        got[variant] = outputs["y"].astype(np.float64)
        bounds[variant] = Bound.of(c.p["cols"], context).tolerance(
            reference["y"].astype(np.float64), inputs["x"] - reference["row_max"][:, None], reference["weight"])
    assert np.all(np.abs(got["online"] - got["three-pass"]) <= bounds["online"] + bounds["three-pass"])


@pytest.mark.parametrize("slug, variant, mapping", kernel_cases())
def test_the_harness_verifies_and_times_each_kernel(slug, variant, mapping):
    c = cell(slug, variant, rows=33, cols=257, data="large", local_size=32, mapping=mapping)
    inputs = inputs_for(c)
    got = measure(c, SOFTMAX, open_all()[slug], inputs, SOFTMAX.reference(c.p, inputs), QUICK)
    assert got["status"] == "verified", f"seed {SEED}: {got['status']}: {got['reason']}"
    assert got["check"]["ok"] and got["check_after"]["ok"]
    assert got["own_traffic"]["bytes_read"] == (8 if variant == "online" else 12) * 33 * 257


# ---- the check fails wrong results ---------------------------------------------------------------
def reference_case(data: str = "normal", rows: int = 6, cols: int = 300):
    c = cell("numpy", "library", rows=rows, cols=cols, data=data)
    inputs = inputs_for(c)
    return c, inputs, SOFTMAX.reference(c.p, inputs)


def verdict(c: Cell, inputs: dict, reference: dict, y: np.ndarray, context: dict | None = None):
    return SOFTMAX.check(c, inputs, reference, {"y": np.asarray(y, np.float32)}, context or {})


def test_the_reference_rounded_to_float32_passes():
    c, inputs, reference = reference_case()
    assert verdict(c, inputs, reference, reference["y"]).ok


@pytest.mark.parametrize("wrong", ["scaled", "swapped", "unnormalised", "nan", "poisoned"])
def test_the_check_rejects_a_wrong_result(wrong):
    c, inputs, reference = reference_case()
    y = reference["y"].copy()
    big = np.unravel_index(np.argmax(y), y.shape)
    if wrong == "scaled":  # one element 1e-4 off: far past ~(C + 30) u
        y[big] *= 1 + 1e-4
    elif wrong == "swapped":  # every row's largest and smallest values exchanged: sums unchanged
        lo, hi = y.argmin(axis=1), y.argmax(axis=1)
        rows = np.arange(y.shape[0])
        y[rows, lo], y[rows, hi] = y[rows, hi], y[rows, lo].copy()
    elif wrong == "unnormalised":  # exp(x - max) without the division
        y = np.exp(inputs["x"] - inputs["x"].max(axis=1, keepdims=True))
    elif wrong == "nan":
        y[big] = np.nan
    else:  # an output nobody wrote
        y[-1, -1] = np.nan
    check = verdict(c, inputs, reference, y)
    assert not check.ok, check.detail


def test_the_check_rejects_a_naive_exp_on_large_logits():
    """Without the max subtracted, exp overflows to inf and inf / inf is NaN."""
    c, inputs, reference = reference_case("large")
    with np.errstate(over="ignore", invalid="ignore"):
        e = np.exp(inputs["x"])
        naive = e / e.sum(axis=1, keepdims=True)
    assert not np.all(np.isfinite(naive))
    assert not verdict(c, inputs, reference, naive).ok


def test_the_check_rejects_a_wrong_shape():
    c, inputs, reference = reference_case()
    assert not verdict(c, inputs, reference, reference["y"][:, :-1]).ok


def test_a_looser_exp_widens_the_bound():
    """The bound grows with the exp error the backend states and with the rescale chain."""
    x = np.array([[-30.0, 0.0]])
    strict, loose = Bound.of(2, {"exp_ulps": 3}), Bound.of(2, {"exp_ulps": 3, "exp_ulps_per_arg": 2})
    rescaled = Bound.of(2, {"exp_ulps": 3, "rescale_chain": 10})
    y, weight = np.array([[1e-13, 1.0]]), np.array([30e-13])
    assert (loose.tolerance(y, x, weight) > strict.tolerance(y, x, weight)).all()
    assert (rescaled.tolerance(y, x, weight) > strict.tolerance(y, x, weight)).all()
    assert strict.tolerance(np.zeros((1, 2)), x, weight).max() == FLOOR


def test_check_rows_reports_the_worst_element():
    c, inputs, reference = reference_case()
    y = reference["y"].copy()
    y[2, 7] *= 1 + 1e-3
    check = check_rows(inputs["x"], y, reference, Bound.of(c.p["cols"], {}))
    assert not check.ok and "[2, 7]" in check.detail


# ---- data, geometry, skips -----------------------------------------------------------------------
def test_extreme_rows_cover_each_pattern():
    c = cell("numpy", "library", rows=8, cols=64, data="extreme")
    x = inputs_for(c)["x"]
    assert np.all(x[0] == x[0, 0]) and np.all(x[4] == x[4, 0])  # equal rows
    assert np.abs(x[1]).max() > 1e38  # x - max overflows float32
    assert np.count_nonzero(x[2] == 0.0) == 1 and x[2].min() < -100  # one dominant value
    assert 0 < np.abs(x[3]).max() < np.finfo(np.float32).tiny  # subnormals
    assert np.all(np.isfinite(x))
    y = SOFTMAX.reference(c.p, {"x": x})["y"]
    assert np.allclose(y[0], 1 / 64) and np.isclose(y[2].max(), 1.0)


def test_geometry_chains():
    group = geometry.plan(cell("x", "online", rows=3, cols=1000, local_size=48, mapping="group"))
    assert (group.tree_top, group.items, group.groups) == (64, 21, 3)
    assert group.serial_chain == group.rescale_chain == 21 + 6
    item = geometry.plan(cell("x", "three-pass", rows=100, cols=17, local_size=64, mapping="item"))
    assert (item.groups, item.global_size, item.serial_chain, item.rescale_chain) == (2, 128, 17, 0)
    assert item.loop_trips == 3 * 17


def test_glsl_skips_rows_longer_than_its_loop_limit():
    glsl = [s for s in slugs(kernel=True) if s.startswith("glsl:")]
    if not glsl:
        pytest.skip(f"glsl: {backends.availability('glsl') or 'no device'}")
    device = open_all()[glsl[0]]
    if not device.info.features.get("loop_limit"):
        pytest.skip(f"{device.info.name} has no loop limit")
    c = cell(glsl[0], "three-pass", rows=2, cols=32768, local_size=64, mapping="item")
    with pytest.raises(Skip, match="loop"):
        SOFTMAX.setup_for(c.variant, c.backend)(c, device, {"x": np.zeros((2, 32768), np.float32)})
