"""Warp-specific blur checks: fused-local against the two-pass tile variant bit for bit, the
clamped apron where the fused window is taller than the image, uint8 rounding and saturation,
items_per_thread that does not divide the width, sliding-private against separable-global bit for
bit (strips that do not divide the height, that exceed it, one-row strips) and exact across strip
boundaries, and what launch_shape records."""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import open_all

from gpgpu.workloads import get
from gpgpu.workloads.blur import gaussian_weights, integer_weights, merged_taps, separable_reference
from gpgpu.workloads.spec import Cell

BLUR = get("blur")
WARP_SLUGS = [s for s in open_all() if s.startswith("warp:")]
KERNEL_VARIANTS = [v for v in BLUR.backend_variants("warp") if not BLUR.variant(v).baseline]
pytestmark = pytest.mark.skipif(not WARP_SLUGS, reason="no Warp device here")


def make_cell(slug: str, variant: str, **overrides) -> Cell:
    params = {"size": 64, "radius": 8, "data": "normal", "input": "random", "pixel": "r32f",
              "host_memory": "copy", "group": "16x8", "weights": "global", "items_per_thread": 1, "strip_rows": 16,
              "row_loads": "shared", **overrides}
    return Cell("blur", variant, slug, tuple((a, params[a]) for a in BLUR.variant_axes(variant)))


def blur(cell: Cell, inputs: dict) -> tuple[np.ndarray, dict]:
    device = open_all()[cell.device]
    launch = BLUR.setup_for(cell.variant, "warp")(cell, device, inputs)
    launch.run()
    device.synchronize()
    return launch.outputs()["image"], launch.launch_shape


def seeded_inputs(cell: Cell, seed: int = 7) -> dict:
    return BLUR.make_inputs(cell.p, np.random.default_rng(seed))


@pytest.mark.parametrize("slug", WARP_SLUGS)
@pytest.mark.parametrize("pixel", ["r32f", "rgba32f", "rgba8"])
@pytest.mark.parametrize("radius, group", [(3, "16x8"), (8, "8x8")])
def test_fused_local_equals_separable_local_bit_for_bit(slug, pixel, radius, group):
    """Same taps, same order, same float32 sums: staging both passes in shared memory (and
    clamping rows in the column pass) must not change a single bit."""
    fused = make_cell(slug, "fused-local", pixel=pixel, radius=radius, group=group)
    inputs = seeded_inputs(fused)
    two_pass, _ = blur(make_cell(slug, "separable-local", pixel=pixel, radius=radius, group=group), inputs)
    one_pass, _ = blur(fused, inputs)
    assert one_pass.dtype == inputs["image"].dtype and one_pass.shape == inputs["image"].shape
    assert np.array_equal(one_pass, two_pass)


@pytest.mark.parametrize("slug", WARP_SLUGS)
@pytest.mark.parametrize("variant", ["separable-local", "fused-local"])
def test_apron_clamps_when_the_window_is_taller_than_the_image(slug, variant):
    """radius 32 on a 64-pixel image with 32x32 groups: the fused window (96 rows) is larger than
    the image, every tile's apron is mostly clamped, and two lit corner pixels must spread
    exactly as the clamp-to-edge reference says. Integer triangle weights on a 0/1 image keep
    every sum exact (at most 1089^2 < 2^24)."""
    cell = make_cell(slug, variant, radius=32, group="32x32")
    image = np.zeros((64, 64), np.float32)
    image[0, 0] = image[-1, -1] = 1.0
    w = integer_weights(32)
    inputs = {"image": image, "weights": w.astype(np.float32), "weights64": w}
    got, _ = blur(cell, inputs)
    want = separable_reference(image, w)
    assert want[0, 0] > want[0, 20] > 0 and want[-1, -1] > 0  # the lit corners spread through the aprons
    assert np.array_equal(got.astype(np.float64), want)


def rgba8_case(slug: str, variant: str, weights: list[float]) -> tuple[np.ndarray, np.ndarray]:
    """A random uint8 RGBA image blurred (radius 1) with hand-picked weights on Warp, and the
    float64 result rounded half to even and saturated to 0..255."""
    cell = make_cell(slug, variant, pixel="rgba8", radius=1)
    image = np.random.default_rng(3).integers(0, 256, (64, 64, 4)).astype(np.uint8)
    w = np.asarray(weights, np.float64)
    inputs = {"image": image, "weights": w.astype(np.float32), "weights64": w}
    got, _ = blur(cell, inputs)
    want = np.clip(np.rint(separable_reference(image, w)), 0, 255)
    return got, want


# The texture variants read uint8 normalised (v / 255, scaled back by 255 after the sums), so a
# sum that is exactly x.5 in integers can land a rounding error either side of the tie: they
# are held to the spec's 1 LSB (test_blur_correctness), not to exact ties.
EXACT_VARIANTS = [v for v in KERNEL_VARIANTS if v not in ("image", "linear-sampling")]


@pytest.mark.parametrize("slug", WARP_SLUGS)
@pytest.mark.parametrize("variant", EXACT_VARIANTS)
def test_rgba8_rounds_half_to_even(slug, variant):
    """Weights (0, 0.5, 0.5) average 2x2 uint8 pixels exactly in float32: the quarters .25, .5
    and .75 all occur, and the stored result must be the nearest integer, ties to even."""
    got, want = rgba8_case(slug, variant, [0.0, 0.5, 0.5])
    assert got.dtype == np.uint8 and got.shape == (64, 64, 4)
    sums = separable_reference(np.random.default_rng(3).integers(0, 256, (64, 64, 4)).astype(np.uint8),
                               np.array([0.0, 0.5, 0.5]))
    assert np.any(sums % 1 == 0.5) and np.any(sums % 1 == 0.25)  # the ties are really there
    assert np.array_equal(got, want.astype(np.uint8))


# linear-sampling is left out: with these weights (0, 1, -2) its merged fetches sit on texel
# centres, but GPUs filter with 8-bit fractions, so even those are not guaranteed exact
SATURATING_VARIANTS = [v for v in KERNEL_VARIANTS if v != "linear-sampling"]


@pytest.mark.parametrize("slug", WARP_SLUGS)
@pytest.mark.parametrize("variant", SATURATING_VARIANTS)
def test_rgba8_saturates_both_ends(slug, variant):
    """Weights (0, 1, -2): sums run from -1020 to 1275 (exact in float32); uint8 storage clamps
    them to 0..255 instead of wrapping."""
    got, want = rgba8_case(slug, variant, [0.0, 1.0, -2.0])
    assert np.any(want == 0) and np.any(want == 255)
    assert np.array_equal(got, want.astype(np.uint8))


@pytest.mark.parametrize("slug", WARP_SLUGS)
@pytest.mark.parametrize("variant", KERNEL_VARIANTS)
@pytest.mark.parametrize("items", [3, 16])
def test_items_per_thread_that_does_not_divide_the_width(slug, variant, items):
    """ceil(64 / 3) = 22 threads (tiles) per row leave the last one partly idle; 16 items make
    a tile wider than the group. Every pixel is still written once and passes the check."""
    cell = make_cell(slug, variant, pixel="rgba32f", items_per_thread=items)
    inputs = seeded_inputs(cell)
    got, shape = blur(cell, inputs)
    check = BLUR.check(cell, inputs, BLUR.reference(cell.p, inputs), {"image": got}, shape)
    assert check.ok, check.detail
    assert shape["items_per_thread"] == items
    rows = cell.p["strip_rows"] if variant == "sliding-private" else 1  # a sliding thread covers a strip
    assert shape["group_pixels"] == [16 * items, 8 * rows]


@pytest.mark.parametrize("slug", WARP_SLUGS)
def test_linear_sampling_records_its_fetches_and_tolerance(slug):
    """radius 8: 17 taps merge into 9 bilinear fetches per pass; the launch says so and carries
    the filter tolerance the check applies."""
    cell = make_cell(slug, "linear-sampling", radius=8)
    inputs = seeded_inputs(cell)
    got, shape = blur(cell, inputs)
    assert shape["fetches_per_pass"] == len(merged_taps(gaussian_weights(8))) == 9
    assert BLUR.variants["linear-sampling"].tolerance == 1e-3
    err = np.abs(got - separable_reference(inputs["image"], inputs["weights64"])).max()
    assert err <= 1e-3 * np.abs(inputs["image"]).max()


@pytest.mark.parametrize("slug", WARP_SLUGS)
@pytest.mark.parametrize("pixel", ["r32f", "rgba32f", "rgba8"])
@pytest.mark.parametrize("radius, strip, items, weights", [
    (8, 7, 1, "global"),  # 64 = 9 * 7 + 1: the last strip is one row
    (3, 1, 3, "constant"),  # one-row strips: the whole window is prologue each time
    (1, 100, 2, "compile-time"),  # a strip longer than the image: one strip per column of pixels
    (8, 16, 16, "global"),  # the widest window: 17 x 16 slots
])
@pytest.mark.parametrize("row_loads", ["shared", "per-tap"])
def test_sliding_private_equals_separable_global_bit_for_bit(slug, pixel, radius, strip, items, weights, row_loads):
    """The same taps in the same order, the row sums kept in registers instead of a float32
    image: not a bit may change, whatever the strip, items or weights mode, and the strips
    cover the image (no poisoned pixel left)."""
    axes = {"pixel": pixel, "radius": radius, "items_per_thread": items, "weights": weights}
    cell = make_cell(slug, "sliding-private", strip_rows=strip, row_loads=row_loads, **axes)
    inputs = seeded_inputs(cell)
    want, _ = blur(make_cell(slug, "separable-global", **axes), inputs)
    got, shape = blur(cell, inputs)
    assert got.dtype == inputs["image"].dtype and got.shape == inputs["image"].shape
    assert np.array_equal(got, want)
    check = BLUR.check(cell, inputs, BLUR.reference(cell.p, inputs), {"image": got}, shape)
    assert check.ok, check.detail
    assert shape["dim"] == [math.ceil(64 / strip), math.ceil(64 / items)]
    assert shape["strip_rows"] == strip


@pytest.mark.parametrize("slug", WARP_SLUGS)
@pytest.mark.parametrize("strip", [5, 7])
def test_sliding_private_is_exact_across_strip_boundaries(slug, strip):
    """Lit pixels on the first and last rows of strips, on the image's top and bottom rows and
    next to its side edges, radius 5: each strip's prologue (the 2r rows above it, clamped at the
    top) and its last rows (clamped at the bottom) must spread them exactly as the clamp-to-edge
    reference. Integer triangle weights on a 0/1 image keep every sum an exact integer (at most 6 * 36^2)."""
    cell = make_cell(slug, "sliding-private", radius=5, strip_rows=strip, items_per_thread=3, data="integer")
    image = np.zeros((64, 64), np.float32)
    for y, x in ((0, 0), (strip - 1, 20), (strip, 21), (2 * strip - 1, 63), (62, 2), (63, 40)):
        image[y, x] = 1.0
    w = integer_weights(5)
    inputs = {"image": image, "weights": w.astype(np.float32), "weights64": w}
    got, _ = blur(cell, inputs)
    want = separable_reference(image, w)
    assert want[strip - 1, 21] > 0 and want[strip, 20] > 0  # the light crosses the strip boundary both ways
    assert np.array_equal(got.astype(np.float64), want)
