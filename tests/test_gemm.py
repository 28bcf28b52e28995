"""gemm: every variant on every device at sizes that are not whole tiles (1, 17, 33, 1000), each
activation, fused and separate epilogues agreeing, integer data exact, half storage (float32 and
exact with integer data), llvmpipe's k-chunked
dispatches bit-identical to one pass, the check rejecting wrong layers, and launch combinations
that cannot exist rejected with their reason before anything is built."""

from __future__ import annotations

import secrets

import numpy as np
import pytest
from conftest import open_all

from gpgpu import backends
from gpgpu.errors import Skip
from gpgpu.harness.measure import MeasureConfig, measure
from gpgpu.workloads import get
from gpgpu.workloads.gemm import gamma, gelu, tolerance
from gpgpu.workloads.gemm import geometry
from gpgpu.workloads.shared import gemm_tiles
from gpgpu.workloads.spec import Cell

GEMM = get("gemm")
SEED = secrets.randbits(32)
QUICK = MeasureConfig(warmup=0, min_samples=2, max_samples=2, budget_s=0.01, end_to_end_budget_s=0.0)
SIZES = [(17, 33, 1000), (1, 1, 1), (33, 17, 7)]  # none a whole tile; K odd or below a slab
# small launch shapes, so that 17 x 33 spans several work-groups and K several slabs
SMALL = {"tile": "16x16x8", "block": "2x4", "items": 4, "group": "8x8", "vector": 4}


def cell(slug: str, variant: str, **params) -> Cell:
    given = {**SMALL, **params}
    values = {a: given.get(a, GEMM.axes[a].default[0]) for a in GEMM.variant_axes(variant)}
    return Cell("gemm", variant, slug, tuple(values.items()))


def declared(slug: str) -> list[str]:
    backend = slug.split(":")[0]
    impl = GEMM.implementations(backend)
    return [v for v in GEMM.backend_variants(backend) if impl and v in getattr(impl, "IMPLEMENTATIONS", {})]


def gemm_slugs() -> list[str]:
    """The devices whose backend has gemm implementations."""
    return [s for s in open_all() if declared(s)]


def cases():
    for slug in gemm_slugs():
        for variant in declared(slug):
            yield pytest.param(slug, variant, id=f"{slug}-{variant}")


def run_once(c: Cell, inputs: dict, device=None) -> np.ndarray:
    device = device or open_all()[c.device]
    launch = GEMM.setup_for(c.variant, c.backend)(c, device, inputs)
    launch.run()
    device.synchronize()
    return launch.outputs()["out"]


def draw(c: Cell) -> tuple[dict, dict]:
    inputs = GEMM.make_inputs(c.p, np.random.default_rng(SEED))
    return inputs, GEMM.reference(c.p, inputs)


def blocked_variant(slug: str) -> str:
    return "simt-tiled" if slug.startswith("warp:") else "library" if "library" in declared(slug) else "blocked-2d"


# ---- every variant against the float64 reference ---------------------------------------------
@pytest.mark.parametrize("slug, variant", cases())
def test_every_variant_matches_float64_at_odd_sizes(slug, variant):
    for m, n, k in SIZES:
        c = cell(slug, variant, m=m, n=n, depth=k, activation="gelu" if k == 7 else "none")
        inputs, ref = draw(c)
        got = measure(c, GEMM, open_all()[slug], inputs, ref, QUICK)
        assert got["status"] == "verified", f"seed {SEED} {c.key()}: {got['status']}: {got['reason']}"
        assert got["check"]["ok"] and got["check_after"]["ok"]


@pytest.mark.parametrize("slug", gemm_slugs())
@pytest.mark.parametrize("activation", ["none", "relu", "gelu"])
def test_each_activation_fused_and_separate_agree(slug, activation):
    """The separate pass adds the bias and activates exactly as the fused store does: the two
    agree to the check's bound (bit for bit where the API evaluates both alike), and both pass."""
    variant = blocked_variant(slug)
    outs = {}
    for epilogue in ("fused", "separate"):
        c = cell(slug, variant, m=17, n=33, depth=300, activation=activation, epilogue=epilogue)
        inputs, ref = draw(c)
        outs[epilogue] = run_once(c, inputs)
        verdict = GEMM.check(c, inputs, ref, {"out": outs[epilogue]})
        assert verdict.ok, f"seed {SEED} {c.key()}: {verdict.detail}"
    bound = gamma(301) * 2 * np.abs(outs["fused"]).max()
    assert np.abs(outs["fused"] - outs["separate"]).max() <= bound
    if activation == "relu":
        assert (outs["fused"] >= 0).all()


@pytest.mark.parametrize("slug", gemm_slugs())
def test_integer_data_is_exact(slug):
    """Small integers: every partial sum is exact in float32, so none and relu match bit for bit."""
    variant = blocked_variant(slug)
    for activation in ("none", "relu"):
        c = cell(slug, variant, m=17, n=33, depth=1000, data="integer", activation=activation)
        inputs, ref = draw(c)
        got = run_once(c, inputs).astype(np.float64)
        want = ref["pre"] if activation == "none" else np.maximum(ref["pre"], 0)
        assert np.array_equal(got, want), f"{c.key()}: max error {np.abs(got - want).max()}"


# ---- half storage ----------------------------------------------------------------------------
@pytest.mark.parametrize("slug, variant", cases())
def test_half_storage_matches_float64_on_every_variant(slug, variant):
    """fp16 storage: X and W are halves in memory on every variant (K % 4 == 0 takes GLSL's packed
    vec4 path, K odd the scalar one), checked against the reference of the same half values."""
    for m, n, k in ((17, 33, 100), (33, 17, 7)):
        c = cell(slug, variant, m=m, n=n, depth=k, activation="gelu" if k == 7 else "none", storage="fp16")
        inputs, ref = draw(c)
        assert inputs["x"].dtype == np.float16 and inputs["w"].dtype == np.float16
        got = measure(c, GEMM, open_all()[slug], inputs, ref, QUICK)
        assert got["status"] == "verified", f"seed {SEED} {c.key()}: {got['status']}: {got['reason']}"


@pytest.mark.parametrize("slug", gemm_slugs())
def test_half_storage_with_integer_data_is_exact(slug):
    """Small integers are exact in half, their products and sums exact in float32: the half-storage
    layer must equal the float64 reference bit for bit, which a kernel that read the packed halves
    as floats (or dropped every other one) cannot."""
    c = cell(slug, blocked_variant(slug), m=17, n=33, depth=1000, data="integer", activation="none",
             storage="fp16")
    inputs, ref = draw(c)
    got = run_once(c, inputs).astype(np.float64)
    assert np.array_equal(got, ref["pre"]), f"{c.key()}: max error {np.abs(got - ref['pre']).max()}"


def test_half_storage_rounds_inputs_once_and_halves_their_traffic():
    single = cell("opencl:any", "naive", m=17, n=33, depth=100)
    half = cell("opencl:any", "naive", m=17, n=33, depth=100, storage="fp16")
    a = GEMM.make_inputs(single.p, np.random.default_rng(1))
    h = GEMM.make_inputs(half.p, np.random.default_rng(1))
    assert np.array_equal(h["x"], a["x"].astype(np.float16)) and h["b"].dtype == np.float32
    assert not np.array_equal(h["x"].astype(np.float32), a["x"])  # normal draws do round
    assert GEMM.traffic(half).bytes == 2 * (17 * 100 + 33 * 100) + 4 * (33 + 17 * 33)
    assert GEMM.traffic(single).bytes - GEMM.traffic(half).bytes == 2 * (17 * 100 + 33 * 100)


# ---- TF32: its own cells and bound; the float32 check catches it inside the worst case ---------
def tf32(a: np.ndarray) -> np.ndarray:
    """float32 values with only TF32's 10 fraction bits kept (truncated, the coarser rounding)."""
    bits = np.ascontiguousarray(a, np.float32).view(np.uint32) & np.uint32(0xFFFFE000)
    return bits.view(np.float32).astype(np.float64)


def tf32_layer(inputs: dict) -> np.ndarray:
    return (tf32(inputs["x"]) @ tf32(inputs["w"]).T + inputs["b"]).astype(np.float32)


@pytest.mark.parametrize("k", [16, 1000, 4096])
def test_tf32_results_fail_the_float32_check_and_pass_their_own(k):
    """A TF32 product passes math=tf32's bound; under math=fp32 it fails, at K = 16 by the bound
    and at large K (where the worst-case bound is wider than TF32's error) by the statistical test."""
    for math_mode, want_ok in (("tf32", True), ("fp32", False)):
        c = Cell("gemm", "library", "numpy:host", (("m", 48), ("n", 32), ("depth", k), ("activation", "none"),
                                                    ("data", "normal"), ("storage", "fp32"), ("math", math_mode)))
        inputs, ref = draw(c)
        verdict = GEMM.check(c, inputs, ref, {"out": tf32_layer(inputs)})
        assert verdict.ok is want_ok, f"{math_mode} K={k}: {verdict.detail}"
    if k == 4096:
        assert "coarser than float32" in verdict.detail and "out of bound" not in verdict.detail


def test_float32_results_pass_the_statistical_test_at_every_depth():
    for k in (16, 1000, 4096):
        c = Cell("gemm", "library", "numpy:host", (("m", 48), ("n", 32), ("depth", k), ("activation", "gelu"),
                                                    ("data", "normal"), ("storage", "fp32"), ("math", "fp32")))
        inputs, ref = draw(c)
        x, w = inputs["x"], inputs["w"]
        sequential = np.zeros((48, 32), np.float32)  # one float32 chain: the worst ordinary order
        for j in range(k):
            sequential += np.outer(x[:, j], w[:, j])
        out = gelu((sequential + inputs["b"]).astype(np.float64)).astype(np.float32)
        verdict = GEMM.check(c, inputs, ref, {"out": out})
        assert verdict.ok, f"K={k}: {verdict.detail}"


@pytest.mark.parametrize("slug", [s for s in gemm_slugs() if s.split(":")[0] in ("numpy", "jax")])
def test_tf32_skips_on_a_cpu_with_the_reason(slug):
    c = cell(slug, "library", m=17, n=33, depth=100, math="tf32")
    inputs, ref = draw(c)
    got = measure(c, GEMM, open_all()[slug], inputs, ref, QUICK)
    assert got["status"] == "skipped" and "tf32" in got["reason"] and "CPU" in got["reason"], got["reason"]


def test_glsl_chunked_k_is_the_one_pass_bit_for_bit():
    """Where loops are limited (llvmpipe) k is split over dispatches that carry float32 partial sums
    in out: the same additions in the same order, so the same bits as one dispatch. The limit is
    lowered so that K = 300 needs several chunks (one slab each, for the tiled kernels)."""
    glsl = [s for s in open_all() if s.startswith("glsl:")]
    if not glsl:
        pytest.skip(f"glsl: {backends.availability('glsl') or 'no device'}")
    device = open_all()[glsl[0]]
    features, saved = device.info.features, device.info.features.get("loop_limit")
    for variant in ("naive", "prefetch", "vec4"):
        c = cell(glsl[0], variant, m=17, n=33, depth=300, activation="gelu")
        inputs, ref = draw(c)
        try:
            features["loop_limit"] = None
            whole = run_once(c, inputs, device)
            features["loop_limit"] = 400
            launch = GEMM.setup_for(c.variant, c.backend)(c, device, inputs)
            assert launch.launch_shape["k_chunks"] > 1
            launch.run()
            device.synchronize()
            chunked = launch.outputs()["out"]
        finally:
            features["loop_limit"] = saved
        assert np.array_equal(whole.view(np.uint32), chunked.view(np.uint32)), variant
        assert GEMM.check(c, inputs, ref, {"out": chunked}).ok


def test_glsl_chunked_k_of_dot_blocked_starts_each_chunk_on_a_vec4():
    """dot-blocked sums each chunk's vec4 lanes into the carried sum (another order of the same
    additions): chunks begin on a multiple of 4, so only the last one has a k tail, and the chunked
    result passes the same bound as one pass."""
    glsl = [s for s in open_all() if s.startswith("glsl:")]
    if not glsl:
        pytest.skip(f"glsl: {backends.availability('glsl') or 'no device'}")
    device = open_all()[glsl[0]]
    features, saved = device.info.features, device.info.features.get("loop_limit")
    c = cell(glsl[0], "dot-blocked", m=17, n=33, depth=301, activation="gelu")
    inputs, ref = draw(c)
    try:
        features["loop_limit"] = 200
        pl = geometry.plan(c)
        chunks = pl.k_chunks(200)
        assert len(chunks) > 1 and all(begin % 4 == 0 for begin, _ in chunks) and chunks[-1][1] == 301
        assert all(pl.loop_iterations(end - begin) <= 200 for begin, end in chunks)
        launch = GEMM.setup_for(c.variant, c.backend)(c, device, inputs)
        assert launch.launch_shape["k_chunks"] == len(chunks)
        launch.run()
        device.synchronize()
        verdict = GEMM.check(c, inputs, ref, launch.outputs())
    finally:
        features["loop_limit"] = saved
    assert verdict.ok, verdict.detail


@pytest.mark.parametrize("slug", [s for s in gemm_slugs() if s.startswith("opencl:")])
def test_dot_blocked_sums_the_k_tail_past_its_widest_vectors(slug):
    """float16 lanes along k: K = 7 is all tail, K = 1000 leaves 8 past the last whole vector,
    K = 1024 none; 17 x 33 leaves rows and columns past the last whole 4x4 block."""
    for k in (7, 1000, 1024):
        c = cell(slug, "dot-blocked", m=17, n=33, depth=k, block="4x4", group="8x1", vector=16)
        inputs, ref = draw(c)
        got = measure(c, GEMM, open_all()[slug], inputs, ref, QUICK)
        assert got["status"] == "verified", f"seed {SEED} {c.key()}: {got['status']}: {got['reason']}"


def test_dot_blocked_owns_contiguous_blocks_and_shares_nothing():
    """A work-item's R x C block: the grid covers every output once; X is read once per column of
    blocks and W once per row of them (nothing is staged in local memory)."""
    c = cell("opencl:any", "dot-blocked", m=17, n=33, depth=100, block="4x2", group="8x1", vector=16)
    pl = geometry.plan(c)
    assert pl.kernel == "dot" and pl.local_bytes == 0 and (pl.gx, pl.gy) == (8, 1)
    gx, gy = pl.global_size
    assert gx * pl.c >= 33 and gy * pl.r >= 17 and (gx - pl.gx) * pl.c < 33
    traffic = geometry.own_traffic(pl)
    assert traffic.bytes_read == 4 * (17 * 100 * 17 + 33 * 100 * 5) + 4 * 33  # 17 column blocks, 5 row blocks


# ---- the check can fail -----------------------------------------------------------------------
def test_check_rejects_wrong_layers():
    c = Cell("gemm", "library", "numpy:host", (("m", 40), ("n", 24), ("depth", 1000), ("activation", "gelu"),
                                                ("data", "normal")))
    inputs, ref = draw(c)
    x, w, b = (inputs[name].astype(np.float64) for name in ("x", "w", "b"))
    right = gelu(x @ w.T + b).astype(np.float32)
    assert GEMM.check(c, inputs, ref, {"out": right}).ok
    missing_term = gelu(x[:, 1:] @ w[:, 1:].T + b).astype(np.float32)  # one k dropped
    no_bias = gelu(x @ w.T).astype(np.float32)
    one_off = right.copy()
    one_off[39, 23] += 1e-2  # a single output, above its worst-case bound (~1.4e-3 at K = 1000)
    unwritten = right.copy()
    unwritten[5, 5] = np.nan
    wrong_activation = (x @ w.T + b).astype(np.float32)
    for name, out in (("missing term", missing_term), ("no bias", no_bias), ("one output off", one_off),
                      ("unwritten output", unwritten), ("no activation", wrong_activation),
                      ("float64", right.astype(np.float64))):
        verdict = GEMM.check(c, inputs, ref, {"out": out})
        assert not verdict.ok, f"{name} passed: {verdict.detail}"
    exact = Cell("gemm", "library", "numpy:host", (("m", 5), ("n", 3), ("depth", 50), ("activation", "relu"),
                                                    ("data", "integer")))
    inputs, ref = draw(exact)
    want = np.maximum(ref["pre"], 0).astype(np.float32)
    assert GEMM.check(exact, inputs, ref, {"out": want}).ok
    want[0, 0] = np.nextafter(want[0, 0], np.float32(np.inf))  # one ulp: integer data is exact
    assert not GEMM.check(exact, inputs, ref, {"out": want}).ok


def test_tolerance_is_gamma_k_plus_one():
    """none and relu: gamma_{K+1} (|X| @ |W|^T + |b|); gelu adds its own evaluation on top."""
    pre, magnitude = np.array([[0.5, -2.0]]), np.array([[10.0, 20.0]])
    plain = tolerance(pre, pre, magnitude, 1000, "none", exact=False)
    assert np.allclose(plain, gamma(1001) * magnitude)
    assert np.array_equal(tolerance(pre, pre, magnitude, 1000, "relu", exact=True), np.zeros_like(pre))
    assert (tolerance(pre, gelu(pre), magnitude, 1000, "gelu", exact=False) > 1.13 * plain).all()


# ---- launch combinations that cannot exist ----------------------------------------------------
@pytest.mark.parametrize("variant, params, words", [
    ("blocked-2d", {"tile": "8x128x32", "block": "16x4"}, "does not divide"),
    ("blocked-2d", {"tile": "8x8x8", "block": "8x8"}, "single work-item"),
    ("blocked-1d", {"tile": "16x16x8", "items": 3}, "items=3 does not divide"),
    ("vec4", {"tile": "32x32x16", "block": "4x2", "vector": 4}, "multiple of vector=4"),
    ("vec4", {"tile": "32x32x16", "block": "4x8", "vector": 16}, "multiple of vector=16"),
    ("vec4", {"tile": "32x32x16", "block": "4x16", "vector": 5}, "vector=5"),
    ("dot-blocked", {"block": "4x4", "vector": 5}, "vector=5"),
])
def test_invalid_launch_combinations_are_skipped_with_the_reason(variant, params, words):
    c = cell("opencl:any", variant, m=64, n=64, depth=64, **params)
    reason = geometry.invalid_launch(variant, c.p)
    assert reason and words in reason
    with pytest.raises(Skip, match=words.split("=")[0]):
        geometry.plan(c)


def test_valid_combinations_pass_and_device_limits_skip():
    c = cell("opencl:any", "prefetch", m=64, n=64, depth=64, tile="128x128x16", block="8x8")
    pl = geometry.plan(c)
    assert (pl.gx, pl.gy, pl.local_size, pl.buffers) == (16, 16, 256, 2)
    assert pl.local_bytes == 4 * 2 * 256 * 16
    with pytest.raises(Skip, match="local memory"):
        pl.check_launch(1024, [1024, 1024], 16384, "limit")
    with pytest.raises(Skip, match="exceeds"):
        pl.check_launch(128, [1024, 1024], None, "the device's max work-group size")


def test_opencl_prefetch_pads_its_slabs_and_counts_the_padding():
    """gemm.cl's staged prefetch pads each slab k-row by 4 floats (bank spread of its transposing
    writes); the local memory it needs, checked against the device's, counts the pad."""
    c = cell("opencl:any", "prefetch", m=64, n=64, depth=64, tile="128x128x16", block="8x8")
    pl = geometry.plan(c).opencl(gpu=True)
    assert pl.pad == 4 and pl.defines()["PAD"] == 4 and pl.defines()["STAGED"] == 1
    assert pl.local_bytes == 4 * 2 * (256 + 8) * 16
    assert geometry.plan(cell("opencl:any", "vec4", tile="128x128x16", block="8x8")).opencl(gpu=True).pad == 0
    on_cpu = geometry.plan(c).opencl(gpu=False)
    assert (on_cpu.staged, on_cpu.pad, on_cpu.local_bytes) == (False, 0, 4 * 2 * 256 * 16)


@pytest.mark.parametrize("slug", [s for s in gemm_slugs() if s.startswith("opencl:")] or ["opencl:none"])
@pytest.mark.parametrize("block", ["8x4", "2x4"])
def test_opencl_prefetch_staged_as_on_a_gpu_matches_float64(slug, block, monkeypatch):
    """The GPU form of the prefetch (staged in registers, padded slabs; 8x4 also the float4 reads
    of QUAD ownership), forced on whatever OpenCL device is here: a kernel that only a GPU runs
    is still checked on every machine. It carries ceil(rows x TK / work-items) elements a
    work-item; where that does not divide (tile 24x16x8, block 8x4: 12 work-items, 128 elements of
    W), the last ones are guarded. At odd sizes, K not a multiple of TK, beside float64."""
    if slug == "opencl:none":
        pytest.skip(f"opencl: {backends.availability('opencl') or 'no device'}")
    as_planned = gemm_tiles.TilePlan.opencl
    monkeypatch.setattr(gemm_tiles.TilePlan, "opencl", lambda self, gpu: as_planned(self, gpu=True))
    for m, n, k in ((50, 37, 61), (24, 16, 8)):
        c = cell(slug, "prefetch", m=m, n=n, depth=k, tile="24x16x8", block=block)
        inputs, ref = draw(c)
        launch = GEMM.setup_for(c.variant, c.backend)(c, open_all()[slug], inputs)
        assert launch.launch_shape["local_bytes"] == 4 * 2 * (24 + 16 + 8) * 8  # the padded slabs
        got = measure(c, GEMM, open_all()[slug], inputs, ref, QUICK)
        assert got["status"] == "verified", f"{c.key()}: {got['status']}: {got['reason']}"


def test_a_tile_api_block_is_its_thread_count_not_the_tiles_outputs():
    """The H100 skipped every tile-api cell: the check took a 64x64 tile's 4096 outputs for its
    block. A tile-api block is tile_threads threads; the A and B tiles must fit shared memory."""
    import types

    from gpgpu.workloads.gemm import warp as gemm_warp

    h100 = types.SimpleNamespace(max_work_group_size=1024, local_mem_bytes=48 * 1024)
    for tile in ("64x64x16", "128x128x16"):
        pl = geometry.plan(cell("warp:cuda:0", "tile-api", m=4096, n=4096, depth=4096, tile=tile, block="1x1"))
        gemm_warp.check_tile_launch(pl, GEMM.axes["tile_threads"].default[0], h100)  # no Skip
    huge = geometry.plan(cell("warp:cuda:0", "tile-api", m=4096, n=4096, depth=4096, tile="128x128x64", block="1x1"))
    with pytest.raises(Skip, match="shared memory"):
        gemm_warp.check_tile_launch(huge, 256, h100)
    with pytest.raises(Skip, match="block limit"):
        gemm_warp.check_tile_launch(huge, 2048, types.SimpleNamespace(max_work_group_size=1024, local_mem_bytes=0))


def test_traffic_counts_flops_and_compulsory_bytes():
    c = cell("opencl:any", "naive", m=17, n=33, depth=1000, activation="gelu")
    t = GEMM.traffic(c)
    assert t.kind == "fma"
    assert t.flops == 2 * 17 * 33 * 1000 + 10 * 17 * 33
    assert t.bytes == 4 * (17 * 1000 + 33 * 1000 + 33 + 17 * 33)


def test_the_plan_skips_invalid_combinations_before_anything_runs(tmp_path):
    """vec4 lanes that do not divide the register block's columns are a planned skip with the
    reason: the matrix holds the restriction, no worker builds the kernel to find out."""
    from gpgpu.harness import matrix as matrix_mod
    from gpgpu.harness.plan import invalid_combinations

    path = tmp_path / "m.toml"
    path.write_text('[[gemm]]\nvariants = ["vec4"]\nm = ["17"]\nn = ["33"]\ndepth = ["100"]\n'
                    'tile = ["16x16x8"]\nblock = ["2x4"]\nvector = [4, 16]\n')
    cells = matrix_mod.expand_all(matrix_mod.load(path), ["opencl:pocl:cpu"], matrix_mod.Selection()).cells
    skips = invalid_combinations(cells)
    lanes = {c.p["vector"]: skips.get(c.key()) for c in cells}
    assert lanes[4] is None
    assert "must be a multiple of vector=16" in lanes[16]
