"""conv2d-layer: every variant on every device at sizes that are no whole tile (H, W odd, C = 1, 3,
17, K not a multiple of the work per item), both filter sides and both layouts, integer data exact,
llvmpipe's k-chunked GEMM bit-identical to one pass, the reference against a plain loop, the check
rejecting wrong layers, and impossible combinations rejected with their reason."""

from __future__ import annotations

import secrets

import numpy as np
import pytest
from conftest import open_all

from gpgpu import backends
from gpgpu.errors import Skip
from gpgpu.harness.measure import MeasureConfig, measure
from gpgpu.workloads import get
from gpgpu.workloads.conv2d_layer import gamma, reference_layer, to_layout
from gpgpu.workloads.conv2d_layer import geometry
from gpgpu.workloads.spec import Cell

CONV = get("conv2d-layer")
SEED = secrets.randbits(32)
QUICK = MeasureConfig(warmup=0, min_samples=2, max_samples=2, budget_s=0.01, end_to_end_budget_s=0.0)
# small launch shapes, so that the images span several work-groups and the taps several slabs
SMALL = {"tile": "16x16x8", "block": "2x4", "vector": 4, "group": "8x4", "per_item": 4}
# (batch, channels, filters, height, width, kernel, layout): both sides, both layouts, C = 1, 3, 17
SIZES = [(2, 1, 5, 7, 5, 3, "nchw"), (1, 3, 8, 13, 11, 5, "nhwc"), (2, 17, 3, 9, 10, 3, "nhwc"),
         (1, 3, 6, 6, 9, 5, "nchw")]


def cell(slug: str, variant: str, **params) -> Cell:
    given = {**SMALL, **params}
    values = {a: given.get(a, CONV.axes[a].default[0]) for a in CONV.variant_axes(variant)}
    return Cell("conv2d-layer", variant, slug, tuple(values.items()))


def sized(slug: str, variant: str, size: tuple, **params) -> Cell:
    n, c, k, h, w, r, layout = size
    return cell(slug, variant, batch=n, channels=c, filters=k, height=h, width=w, kernel=r, layout=layout, **params)


def declared(slug: str) -> list[str]:
    impl = CONV.implementations(slug.split(":")[0])
    return [v for v in CONV.backend_variants(slug.split(":")[0]) if impl and v in getattr(impl, "IMPLEMENTATIONS", {})]


def cases():
    for slug in open_all():
        for variant in declared(slug):
            yield pytest.param(slug, variant, id=f"{slug}-{variant}")


def draw(c: Cell) -> tuple[dict, dict]:
    inputs = CONV.make_inputs(c.p, np.random.default_rng(SEED))
    return inputs, CONV.reference(c.p, inputs)


def run_once(c: Cell, inputs: dict, device=None) -> np.ndarray:
    device = device or open_all()[c.device]
    launch = CONV.setup_for(c.variant, c.backend)(c, device, inputs)
    launch.run()
    device.synchronize()
    return launch.outputs()["out"]


# ---- every variant against the float64 reference ---------------------------------------------
@pytest.mark.parametrize("slug, variant", cases())
def test_every_variant_matches_float64_at_odd_sizes(slug, variant):
    for size in SIZES:
        c = sized(slug, variant, size, activation="relu" if size[1] != 17 else "none")
        inputs, ref = draw(c)
        got = measure(c, CONV, open_all()[slug], inputs, ref, QUICK)
        assert got["status"] == "verified", f"seed {SEED} {c.key()}: {got['status']}: {got['reason']}"
        assert got["check"]["ok"] and got["check_after"]["ok"]


@pytest.mark.parametrize("slug, variant", cases())
def test_integer_data_is_exact(slug, variant):
    """Small integers: every partial sum is exact in float32, so the output equals the reference."""
    for size in SIZES[1:3]:
        c = sized(slug, variant, size, data="integer", activation="none")
        inputs, ref = draw(c)
        got = np.asarray(run_once(c, inputs), np.float64)
        want = to_layout(ref["pre"], c.p["layout"]).reshape(-1)
        assert np.array_equal(got.reshape(-1), want), f"{c.key()}: max error {np.abs(got.reshape(-1) - want).max()}"


def test_glsl_chunked_taps_are_the_one_pass_bit_for_bit():
    """Where loops are limited (llvmpipe) the depth C R R is split over dispatches carrying float32
    partial sums in out (stored NCHW through the layer's OUT_INDEX): the same bits as one pass."""
    glsl = [s for s in open_all() if s.startswith("glsl:")]
    if not glsl:
        pytest.skip(f"glsl: {backends.availability('glsl') or 'no device'}")
    device = open_all()[glsl[0]]
    features, saved = device.info.features, device.info.features.get("loop_limit")
    for variant in ("im2col", "implicit-gemm"):
        c = sized(glsl[0], variant, SIZES[2][:-1] + ("nchw",))
        inputs, ref = draw(c)
        try:
            features["loop_limit"] = None
            whole = run_once(c, inputs, device)
            features["loop_limit"] = 400
            launch = CONV.setup_for(c.variant, c.backend)(c, device, inputs)
            assert launch.launch_shape["k_chunks"] > 1
            launch.run()
            device.synchronize()
            chunked = launch.outputs()["out"]
        finally:
            features["loop_limit"] = saved
        assert np.array_equal(whole.view(np.uint32), chunked.view(np.uint32)), variant
        assert CONV.check(c, inputs, ref, {"out": chunked}).ok


# ---- the reference and the check --------------------------------------------------------------
def loop_convolution(x: np.ndarray, w: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The definition, term by term, in float64: zero outside the image, no kernel flip."""
    n, c, h, wd = x.shape
    k, r = w.shape[0], w.shape[2]
    pad = r // 2
    out = np.empty((n, k, h, wd))
    for i in range(n):
        for f in range(k):
            for y in range(h):
                for xx in range(wd):
                    total = float(b[f])
                    for ch in range(c):
                        for dy in range(r):
                            for dx in range(r):
                                sy, sx = y + dy - pad, xx + dx - pad
                                if 0 <= sy < h and 0 <= sx < wd:
                                    total += float(w[f, ch, dy, dx]) * float(x[i, ch, sy, sx])
                    out[i, f, y, xx] = total
    return out


def test_reference_is_the_definition():
    c = sized("numpy:cpu", "library", (2, 3, 2, 5, 4, 3, "nchw"))
    inputs, ref = draw(c)
    assert np.allclose(ref["pre"], loop_convolution(inputs["x_nchw"], inputs["w"], inputs["b"]), rtol=1e-12, atol=1e-12)
    magnitude = loop_convolution(np.abs(inputs["x_nchw"]), np.abs(inputs["w"]), np.abs(inputs["b"]))
    assert np.allclose(ref["magnitude"], magnitude, rtol=1e-12)


def test_check_rejects_wrong_layers():
    c = sized("numpy:cpu", "library", (2, 17, 5, 9, 7, 3, "nchw"), activation="relu")
    inputs, ref = draw(c)
    x, w, b = inputs["x_nchw"], inputs["w"], inputs["b"]
    right = np.maximum(ref["pre"], 0).astype(np.float32)
    assert CONV.check(c, inputs, ref, {"out": right}).ok
    # the kernel flipped: a true convolution, not the correlation CNNs compute
    flipped = np.maximum(reference_layer(x, w[:, :, ::-1, ::-1].copy(), b)["pre"], 0).astype(np.float32)
    no_bias = np.maximum(ref["pre"] - b[None, :, None, None], 0).astype(np.float32)
    reversed_pixels = right[:, :, ::-1, ::-1].copy()  # a layout or indexing slip
    one_off = right.copy()
    one_off[1, 4, 8, 6] += 1e-2 + 0.01 * abs(one_off[1, 4, 8, 6])  # one output, far above its bound
    unwritten = right.copy()
    unwritten[0, 0, 0, 0] = np.nan
    no_relu = ref["pre"].astype(np.float32)
    for name, out in (("flipped kernel", flipped), ("no bias", no_bias), ("pixels reversed", reversed_pixels),
                      ("one output off", one_off), ("unwritten output", unwritten), ("no relu", no_relu),
                      ("float64", right.astype(np.float64))):
        verdict = CONV.check(c, inputs, ref, {"out": out})
        assert not verdict.ok, f"{name} passed: {verdict.detail}"
    nhwc = sized("numpy:cpu", "library", (1, 3, 4, 5, 6, 3, "nhwc"), activation="none")
    inputs, ref = draw(nhwc)
    want = ref["pre"].astype(np.float32)
    assert CONV.check(nhwc, inputs, ref, {"out": to_layout(want, "nhwc")}).ok
    assert not CONV.check(nhwc, inputs, ref, {"out": want}).ok, "an NCHW output passed for nhwc"


def test_check_rejects_edge_clamped_padding():
    """Replicating the border instead of zero padding (conv2d's clamp-to-edge) is a wrong layer."""
    c = sized("numpy:cpu", "library", (1, 2, 3, 6, 5, 5, "nchw"), activation="none")
    inputs, ref = draw(c)
    pad = 2
    replicated = np.pad(inputs["x_nchw"], ((0, 0), (0, 0), (pad, pad), (pad, pad)), mode="edge")
    # same-size output from the replicated input: a 'valid' convolution of the edge-padded image
    windows = np.lib.stride_tricks.sliding_window_view(replicated.astype(np.float64), (5, 5), axis=(2, 3))
    clamped = np.einsum("nchwij,kcij->nkhw", windows, inputs["w"].astype(np.float64)) + inputs["b"][None, :, None, None]
    assert not CONV.check(c, inputs, ref, {"out": clamped.astype(np.float32)}).ok
    exact = sized("numpy:cpu", "library", (1, 2, 3, 4, 5, 3, "nchw"), data="integer", activation="none")
    inputs, ref = draw(exact)
    want = ref["pre"].astype(np.float32)
    assert CONV.check(exact, inputs, ref, {"out": want}).ok
    want[0, 0, 0, 0] = np.nextafter(want[0, 0, 0, 0], np.float32(np.inf))  # one ulp: integer data is exact
    assert not CONV.check(exact, inputs, ref, {"out": want}).ok


def test_tolerance_is_gamma_of_the_taps_plus_bias():
    c = sized("numpy:cpu", "library", (1, 17, 2, 4, 4, 5, "nchw"))
    inputs, ref = draw(c)
    verdict = CONV.check(c, inputs, ref, {"out": np.maximum(ref["pre"], 0).astype(np.float32)})
    assert "gamma_426" in verdict.detail  # C R R + 1 = 17 x 25 + 1
    assert verdict.tolerance <= gamma(426) * ref["magnitude"].max()


# ---- geometry ---------------------------------------------------------------------------------
@pytest.mark.parametrize("variant, params, words", [
    ("direct", {"kernel": 4}, "odd filter side"),
    ("im2col", {"tile": "16x16x8", "block": "4x3"}, "choices"),
    ("im2col", {"tile": "8x8x8", "block": "8x8"}, "single work-item"),
    ("implicit-gemm", {"tile": "16x16x8", "block": "2x4", "vector": 8}, "multiple of vector=8"),
    ("implicit-gemm", {"tile": "8x8x8", "block": "4x16", "vector": 4}, "does not divide"),
])
def test_invalid_combinations_are_skipped_with_the_reason(variant, params, words):
    if words == "choices":  # a block the axis does not offer is refused by the axis itself
        with pytest.raises(Exception):
            CONV.axes["block"].parse(params["block"])
        return
    c = cell("opencl:any", variant, **params)
    reason = CONV.invalid(c)
    assert reason and words in reason
    if variant != "direct":
        with pytest.raises(Skip, match=words.split("=")[0]):
            geometry.gemm_plan(c, c.p["vector"])


def test_traffic_counts_flops_and_compulsory_bytes():
    c = sized("opencl:any", "direct", (2, 17, 5, 9, 7, 3, "nchw"))
    t = CONV.traffic(c)
    assert t.kind == "fma"
    assert t.flops == 2 * 2 * 5 * 9 * 7 * 17 * 9
    assert t.bytes == 4 * (2 * 17 * 9 * 7 + 5 * 17 * 9 + 5 + 2 * 5 * 9 * 7)
    s, pl = geometry.gemm_plan(sized("opencl:any", "im2col", (2, 17, 5, 9, 7, 3, "nchw")), 4)
    assert (pl.m, pl.n, pl.k) == (2 * 9 * 7, 5, 17 * 9)
    im2col_bytes = geometry.gemm_traffic(s, pl, False).bytes - geometry.gemm_traffic(s, pl, True).bytes
    assert im2col_bytes == 2 * 4 * pl.m * pl.k  # the buffer written once and read once more
