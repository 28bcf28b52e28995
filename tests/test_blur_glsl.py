"""GLSL blur specifics the registry-wide correctness test does not reach: the rgba8 store's
rounding (half to even) and saturation, widths that items_per_thread does not divide, the
clamp-to-edge apron in the corners of partial work-groups, shared-memory sizing with items,
the rgba8 poison, and sliding-private's strips (bit-equal to separable-global)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import open_all

from gpgpu.errors import Skip
from gpgpu.workloads import get
from gpgpu.workloads.blur import gaussian_weights, separable_reference
from gpgpu.workloads.blur import glsl as blur_glsl
from gpgpu.workloads.spec import Cell

BLUR = get("blur")
KERNEL_VARIANTS = tuple(blur_glsl.PASSES)
BUFFER_VARIANTS = ("direct-2d", "separable-global", "separable-local", "fused-local", "sliding-private")


def glsl_device():
    devices = [d for slug, d in open_all().items() if slug.startswith("glsl:")]
    if not devices:
        pytest.skip("no GLSL device here (GPGPU_TEST_BACKENDS or the glsl extra / EGL)")
    return devices[0]


def make_cell(device, variant: str, **overrides) -> Cell:
    params = {"size": 64, "radius": 1, "data": "normal", "input": "random", "pixel": "rgba8",
              "host_memory": "copy", "group": "8x8", "weights": "global", "items_per_thread": 1, "strip_rows": 16,
              "row_loads": "shared", **overrides}
    return Cell("blur", variant, device.info.slug, tuple({a: params[a] for a in BLUR.variant_axes(variant)}.items()))


def blur(device, cell: Cell, image: np.ndarray, weights: np.ndarray):
    inputs = {"image": image, "weights": weights.astype(np.float32), "weights64": weights.astype(np.float64)}
    launch = blur_glsl.setup(cell, device, inputs)
    launch.run()
    return launch.outputs()["image"], inputs, launch


# Dyadic weights: every row and column sum is a multiple of 1/16, exact in float32, so the
# float64 reference is what the shader sums and ties (x.5) are real ties.
DYADIC = {"in-range": np.array([0.25, 0.5, 0.25]), "saturating": np.array([-0.5, 2.0, -0.5])}


@pytest.mark.parametrize("weights", list(DYADIC), ids=list(DYADIC))
@pytest.mark.parametrize("variant", KERNEL_VARIANTS)
def test_rgba8_store_rounds_half_to_even_and_saturates(variant, weights):
    device = glsl_device()
    image = np.random.default_rng(7).integers(0, 256, (64, 64, 4)).astype(np.uint8)
    got, inputs, _ = blur(device, make_cell(device, variant), image, DYADIC[weights])
    exact = separable_reference(image, inputs["weights64"])
    want = np.clip(np.round(exact), 0, 255)  # numpy rounds half to even
    ties = np.abs(exact - np.floor(exact) - 0.5) < 1e-9
    assert got.dtype == np.uint8 and got.shape == image.shape
    assert ties.sum() > 100, "the image should exercise ties"
    if weights == "saturating":
        assert (exact < 0).any() and (exact > 255).any()
    if variant in BUFFER_VARIANTS:
        np.testing.assert_array_equal(got, want)
    else:
        # an RGBA8 texture samples c / 255 (not exact in float): ties may go either way, the
        # rest must round to the nearest integer, saturated
        away = np.abs(exact - np.floor(exact) - 0.5) > 1e-3
        np.testing.assert_array_equal(got[away], want[away])
        assert np.abs(got.astype(np.float64) - want).max() <= 1


def corner_impulses(side: int, pixel: str) -> np.ndarray:
    """Zero but for one hot corner per channel (R top-left, G top-right, B bottom-left, A
    bottom-right; r32f: all four, valued 1..4): a zero-padded or mis-indexed apron changes the
    corner sums."""
    image = np.zeros((side, side, 4), np.float32)
    for c, (y, x) in enumerate(((0, 0), (0, side - 1), (side - 1, 0), (side - 1, side - 1))):
        image[y, x, c] = 1.0
    return np.ascontiguousarray(image @ np.float32([1, 2, 3, 4])) if pixel == "r32f" else image


# rgba32f x 16 items would need over 32 KiB of shared memory in the local variants (llvmpipe's limit)
@pytest.mark.parametrize("pixel, items", [("r32f", 1), ("r32f", 3), ("r32f", 16), ("rgba32f", 1), ("rgba32f", 3)])
@pytest.mark.parametrize("variant", KERNEL_VARIANTS)
def test_corner_apron_when_items_do_not_divide_the_width(variant, pixel, items):
    """A 100-pixel side: 8 x items does not divide it, so the last group along x is partial and
    the bottom-right corner lies in it."""
    device = glsl_device()
    cell = make_cell(device, variant, size=100, radius=8, pixel=pixel, items_per_thread=items)
    got, inputs, launch = blur(device, cell, corner_impulses(100, pixel), gaussian_weights(8))
    check = BLUR.check(cell, inputs, BLUR.reference(cell.p, inputs), {"image": got}, launch.check_context)
    assert check.ok, check.detail
    assert launch.launch_shape["dispatch"][0] == -(-100 // (8 * items))


def test_items_per_thread_sets_the_dispatch_and_shape():
    device = glsl_device()
    cell = make_cell(device, "separable-global", size=1024, group="16x16", items_per_thread=3)
    inputs = BLUR.make_inputs(cell.p, np.random.default_rng(0))
    shape = blur_glsl.setup(cell, device, inputs).launch_shape
    assert shape["items_per_thread"] == 3
    assert shape["dispatch"] == [22, 64] and shape["group_pixels"] == [48, 16]  # ceil(1024 / 48) = 22


def test_shared_memory_counts_items_and_channels():
    device = glsl_device()
    narrow = make_cell(device, "fused-local", radius=8, pixel="r32f", group="16x8", items_per_thread=1)
    wide = make_cell(device, "fused-local", radius=8, pixel="rgba32f", group="16x8", items_per_thread=4)
    # (8 + 16) rows of (16 + 16) apron-wide plus 16 blurred floats
    assert blur_glsl.require_shared_memory(narrow, 16, 8, 1, None) == 4 * 24 * (32 + 16)
    # the tile is 16 x 4 pixels wide, a vec4 each
    assert blur_glsl.require_shared_memory(wide, 16, 8, 4, None) == 16 * 24 * (64 + 16 + 64)
    with pytest.raises(Skip, match="items_per_thread=4"):
        blur_glsl.require_shared_memory(wide, 16, 8, 4, 32768)


def test_rgba8_output_is_poisoned_before_the_first_launch():
    device = glsl_device()
    cell = make_cell(device, "separable-global")
    inputs = BLUR.make_inputs(cell.p, np.random.default_rng(0))
    launch = blur_glsl.setup(cell, device, inputs)
    assert (launch.outputs()["image"] == 255).all()  # every byte 0xFF until a pass writes
    launch.run()
    assert BLUR.check(cell, inputs, BLUR.reference(cell.p, inputs), launch.outputs(), launch.check_context).ok


# strips of 1 row (the whole window refilled per row), 7 (does not divide 100: the last strip is
# partial) and 128 (longer than the image: one strip per column, cut at the bottom)
@pytest.mark.parametrize("strip", [1, 7, 128])
@pytest.mark.parametrize("pixel, items", [("r32f", 1), ("r32f", 3), ("rgba32f", 3)])
@pytest.mark.parametrize("data", ["integer", "normal"])
@pytest.mark.parametrize("row_loads", ["shared", "per-tap"])
def test_sliding_private_equals_separable_global(data, pixel, items, strip, row_loads):
    """The same row taps and column taps in the same order as separable-global, through a private
    window instead of an intermediate buffer: the stored floats are the same, bit for bit (integer
    data is also exact against the float64 reference). A 100-pixel side with group 8x8: neither
    8 x items nor 8 x strip divides it, so the bottom-right groups are partial."""
    device = glsl_device()
    rng = np.random.default_rng(11)
    cell = make_cell(device, "sliding-private", size=100, radius=8, data=data, pixel=pixel,
                     items_per_thread=items, strip_rows=strip, row_loads=row_loads)
    inputs = BLUR.make_inputs(cell.p, rng)
    got, _, launch = blur(device, cell, inputs["image"], inputs["weights64"])
    base = make_cell(device, "separable-global", size=100, radius=8, data=data, pixel=pixel, items_per_thread=items)
    want, _, _ = blur(device, base, inputs["image"], inputs["weights64"])
    np.testing.assert_array_equal(got, want)  # the output was NaN-poisoned: every pixel is written
    check = BLUR.check(cell, inputs, BLUR.reference(cell.p, inputs), {"image": got}, launch.check_context)
    assert check.ok, check.detail
    if data == "integer":
        assert check.max_abs_err == 0
    shape = launch.launch_shape
    assert shape["strip_rows"] == strip
    assert shape["dispatch"] == [math.ceil(100 / (8 * items)), math.ceil(math.ceil(100 / strip) / 8)]
    assert shape["group_pixels"] == [8 * items, 8 * strip]


# The phased ring (constant slot indices, the path NVIDIA's compiler gets) forced on this device:
# strips shorter than one pass of 17 rows (1, 7), 20 (a whole pass and a partial one) and 128 (past
# the image's 100 rows). r32f only: Mesa takes minutes to compile a phased vec4 ring.
@pytest.mark.parametrize("strip", [1, 7, 20, 128])
@pytest.mark.parametrize("items", [1, 3])
def test_phased_ring_equals_separable_global(monkeypatch, items, strip):
    device = glsl_device()
    monkeypatch.setattr(blur_glsl, "phased_ring", lambda info: True)
    rng = np.random.default_rng(5)
    cell = make_cell(device, "sliding-private", size=100, radius=8, data="normal", pixel="r32f",
                     items_per_thread=items, strip_rows=strip)
    inputs = BLUR.make_inputs(cell.p, rng)
    got, _, launch = blur(device, cell, inputs["image"], inputs["weights64"])
    assert launch.launch_shape["ring"] == "phased"
    base = make_cell(device, "separable-global", size=100, radius=8, data="normal", pixel="r32f",
                     items_per_thread=items)
    want, _, _ = blur(device, base, inputs["image"], inputs["weights64"])
    np.testing.assert_array_equal(got, want)


def test_sliding_private_dispatch_divides_rows_by_strip():
    device = glsl_device()
    cell = make_cell(device, "sliding-private", size=1024, group="16x1", items_per_thread=4, strip_rows=64)
    inputs = BLUR.make_inputs(cell.p, np.random.default_rng(0))
    launch = blur_glsl.setup(cell, device, inputs)
    assert launch.launch_shape["dispatch"] == [16, 16]  # 1024 / (16 x 4) by 1024 / 64
    assert launch.launch_shape["global_size"] == [256, 16]
    launch.run()
    assert BLUR.check(cell, inputs, BLUR.reference(cell.p, inputs), launch.outputs(), launch.check_context).ok
