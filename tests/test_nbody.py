"""nbody beyond the generated correctness cells (tests/test_correctness.py runs the verify preset's):
one step against the float64 reference on every kernel device, bit-identical gathers (run twice,
set up twice, and llvmpipe's j-chunked dispatches against one pass), ten steps of the simulation
(energy drift, the float64 trajectory, nothing NaN), momentum conserved to the check's own bound, the
reference against a two-body case worked by hand, the check failing wrong steps, and the geometry's
chunks within the loop limit."""

from __future__ import annotations

import secrets

import numpy as np
import pytest
from conftest import open_all

from gpgpu import backends
from gpgpu.errors import BadInput, GpgpuError, Skip
from gpgpu.harness.measure import MeasureConfig, measure
from gpgpu.workloads import get
from gpgpu.workloads.nbody import (
    CHECK_ALL,
    DT,
    EPS2,
    SHELL,
    TERM_ULPS,
    U,
    accelerations,
    initial_state,
    kinetic_energy,
    potential_energy,
)
from gpgpu.workloads.nbody import geometry
from gpgpu.workloads.nbody.simulation import simulation
from gpgpu.workloads.spec import Cell

NBODY = get("nbody")
SEED = secrets.randbits(32)
QUICK = MeasureConfig(warmup=0, min_samples=2, max_samples=3, budget_s=0.01, end_to_end_budget_s=0.0)
KERNEL_VARIANTS = ("naive", "tiled-local", "tiled-unrolled")
N = 300  # not a whole number of tiles (64) nor of blocks (64 x 4)


def kernel_slugs() -> list[str]:
    return [s for s in open_all() if s.split(":")[0] in backends.KERNEL_BACKENDS]


def cell(slug: str, variant: str, **params) -> Cell:
    values = {a: params.get(a, NBODY.axes[a].default[0]) for a in NBODY.variant_axes(variant)}
    return Cell("nbody", variant, slug, tuple(values.items()))


def step_once(c: Cell, inputs: dict, device=None) -> dict:
    """Set up, run one step, return the outputs (a Skip propagates)."""
    device = device or open_all()[c.device]
    launch = NBODY.setup_for(c.variant, c.backend)(c, device, inputs)
    launch.run()
    device.synchronize()
    return launch.outputs()


def cases():
    for slug in kernel_slugs():
        for variant in KERNEL_VARIANTS:
            yield pytest.param(slug, variant, id=f"{slug}-{variant}")


def require_kernel_devices():
    if not kernel_slugs():
        reasons = {b: backends.availability(b) for b in backends.KERNEL_BACKENDS}
        pytest.skip(f"no kernel backend available: {reasons}")


# ---- one step against the float64 reference ----------------------------------------------------
@pytest.mark.parametrize("slug, variant", cases())
@pytest.mark.parametrize("rsqrt", ["builtin", "newton"])
def test_one_step_matches_float64(slug, variant, rsqrt):
    c = cell(slug, variant, n=N, rsqrt=rsqrt)
    inputs = NBODY.make_inputs(c.p, np.random.default_rng(SEED))
    got = measure(c, NBODY, open_all()[slug], inputs, NBODY.reference(c.p, inputs), QUICK)
    assert got["status"] == "verified", f"seed {SEED}: {got['status']}: {got['reason']}"
    assert got["check"]["ok"] and got["check_after"]["ok"]
    assert got["check_context"]["serial_chain"] == N


# ---- determinism --------------------------------------------------------------------------------
@pytest.mark.parametrize("slug, variant", cases())
def test_gather_is_bit_identical_run_to_run(slug, variant):
    """A gather: each body sums its terms in a fixed order, so a second setup and a second launch
    give the same bits."""
    c = cell(slug, variant, n=N)
    inputs = NBODY.make_inputs(c.p, np.random.default_rng(SEED))
    first = step_once(c, inputs)
    device = open_all()[slug]
    launch = NBODY.setup_for(c.variant, c.backend)(c, device, inputs)
    for _ in range(2):
        launch.run()
        device.synchronize()
        again = launch.outputs()
        for name in ("x", "v"):
            assert np.array_equal(first[name].view(np.uint32), again[name].view(np.uint32)), name


@pytest.mark.parametrize("variant", KERNEL_VARIANTS)
def test_glsl_chunked_gather_is_the_one_pass_bit_for_bit(variant):
    """Where loops are limited (llvmpipe) the gather is split into dispatches that carry float32
    partial sums: the same additions in the same order, so the same bits as one dispatch. The
    limit is lowered here so that 300 bodies need several chunks."""
    glsl = [s for s in kernel_slugs() if s.startswith("glsl:")]
    if not glsl:
        pytest.skip(f"glsl: {backends.availability('glsl') or 'no device'}")
    device = open_all()[glsl[0]]
    c = cell(glsl[0], variant, n=N)
    inputs = NBODY.make_inputs(c.p, np.random.default_rng(SEED))
    features = device.info.features
    saved = features.get("loop_limit")
    try:
        features["loop_limit"] = None
        whole = step_once(c, inputs, device)
        features["loop_limit"] = 100
        launch = NBODY.setup_for(c.variant, c.backend)(c, device, inputs)
        assert launch.launch_shape["j_chunks"] > 1
        launch.run()
        device.synchronize()
        chunked = launch.outputs()
    finally:
        features["loop_limit"] = saved
    for name in ("x", "v"):
        assert np.array_equal(whole[name].view(np.uint32), chunked[name].view(np.uint32)), name
    ref = NBODY.reference(c.p, inputs)
    assert NBODY.check(c, inputs, ref, chunked, {"serial_chain": N}).ok


# ---- ten steps of the simulation ----------------------------------------------------------------
def float64_trajectory(n: int, seed: int, steps: int) -> tuple[np.ndarray, np.ndarray]:
    state = initial_state(n, np.random.default_rng(seed))
    x, v = state["x"].astype(np.float64), state["v"].astype(np.float64)
    for _ in range(steps):
        a, _ = accelerations(x)
        v[:, :3] += a * DT
        x[:, :3] += v[:, :3] * DT
    return x, v


@pytest.mark.parametrize("slug, variant", cases())
def test_ten_steps_conserve_energy_and_follow_float64(slug, variant):
    """Semi-implicit Euler keeps the energy to O(dt): over 10 steps of this collapsing shell the
    float64 integration drifts 1.8e-4 (relative), so the bound is 5e-4; the float32 run must also
    end within 1e-6 (relative) of the float64 run's energy and within 1e-5 of the frame's size of its
    positions (both measured ~100x inside), with nothing NaN."""
    n, steps = 256, 10
    sim = simulation(open_all()[slug], variant, {"n": n}, SEED)
    e0 = sim.energy()
    sim.step(steps)
    positions = sim.positions()
    assert positions.shape == (n, 3) and positions.dtype == np.float32
    assert np.all(np.isfinite(positions)) and np.all(np.isfinite(sim.velocities()))
    e1 = sim.energy()
    x64, v64 = float64_trajectory(n, SEED, steps)
    e64 = kinetic_energy(x64, v64) + potential_energy(x64)
    assert abs(e1 - e0) <= 5e-4 * abs(e0)
    assert abs(e1 - e64) <= 1e-6 * abs(e0)
    assert np.abs(positions - x64[:, :3]).max() <= 1e-5 * 2 * SHELL[1]
    assert sim.steps == steps
    sim.close()


def test_simulation_interface():
    require_kernel_devices()
    slug = kernel_slugs()[0]
    sim = simulation(open_all()[slug], "tiled-unrolled", {"n": 100, "unroll": 2}, 5)
    lo, hi = sim.bounds
    assert lo.shape == hi.shape == (3,) and np.all(lo < hi)
    assert np.all(sim.positions() >= lo) and np.all(sim.positions() <= hi)  # the initial shell is framed
    assert 0 < sim.radius < hi[0] - lo[0]
    assert sim.name.startswith(f"nbody/tiled-unrolled {slug} n=100") and "unroll=2" in sim.name
    before = sim.positions()
    sim.step()
    assert not np.array_equal(before, sim.positions())
    with pytest.raises(GpgpuError, match="baseline"):
        simulation(open_all()[slug], "library", {"n": 100}, 5)
    with pytest.raises(BadInput):
        simulation(open_all()[slug], "naive", {"n": 100, "nonsense": 1}, 5)
    sim.close()


# ---- momentum -----------------------------------------------------------------------------------
@pytest.mark.parametrize("slug, variant", [*cases(), pytest.param("numpy:cpu", "library", id="numpy-library")])
def test_momentum_is_conserved_to_the_check_bound(slug, variant):
    """Equal masses, pairwise antisymmetric forces: the step's total momentum change is exactly
    zero in exact arithmetic. What is left is each body's velocity error, which the check bounds by
    tol_v: so |sum_i m (v'_i - v_i)| <= sum_i m tol_v,i per component."""
    if slug not in open_all():
        pytest.skip(f"{slug} is not available here")
    c = cell(slug, variant, n=N)
    inputs = NBODY.make_inputs(c.p, np.random.default_rng(SEED))
    ref = NBODY.reference(c.p, inputs)
    assert ref["index"].size == N and len(set(inputs["x"][:, 3].tolist())) == 1  # every body, equal masses
    out = step_once(c, inputs)
    m = inputs["x"][:, 3].astype(np.float64)
    dp = m @ (out["v"][:, :3].astype(np.float64) - inputs["v"][:, :3].astype(np.float64))
    tol_a = (TERM_ULPS + N) * U * ref["magnitude"]
    tol_v = DT * tol_a + 2 * U * (np.abs(ref["v"]) + DT * np.abs(ref["a"]))
    bound = m @ tol_v
    scale = m @ np.abs(ref["a"] * DT)
    assert np.all(np.abs(dp) <= bound), (dp, bound)
    assert np.all(bound < 0.01 * scale)  # the bound is far below the momentum each body gains


# ---- the reference and the check ----------------------------------------------------------------
def test_reference_matches_two_bodies_by_hand():
    x = np.zeros((2, 4), np.float32)
    x[1, 0], x[:, 3] = 0.5, [2.0, 3.0]
    a, s = accelerations(x)
    d2 = 0.25 + EPS2
    assert a[0] == pytest.approx([3.0 * 0.5 / d2 ** 1.5, 0, 0], rel=1e-14)
    assert a[1] == pytest.approx([-2.0 * 0.5 / d2 ** 1.5, 0, 0], rel=1e-14)
    assert np.array_equal(s, np.abs(a))


def test_initial_state_is_seeded_and_a_rotating_shell():
    one, two = initial_state(500, np.random.default_rng(3)), initial_state(500, np.random.default_rng(3))
    assert np.array_equal(one["x"], two["x"]) and np.array_equal(one["v"], two["v"])
    radius = np.linalg.norm(one["x"][:, :3], axis=1)
    assert SHELL[0] - 1e-6 <= radius.min() and radius.max() <= SHELL[1] + 1e-6
    assert one["x"][:, 3].sum() == pytest.approx(1.0, rel=1e-6)
    assert np.allclose(np.einsum("ij,ij->i", one["v"][:, :3], one["x"][:, :3]), 0, atol=1e-6)  # v is tangential


def reference_step(inputs: dict) -> dict:
    """The float64 step rounded to float32: what a perfect kernel writes."""
    a, _ = accelerations(inputs["x"])
    x, v = inputs["x"].astype(np.float64), inputs["v"].astype(np.float64)
    v[:, :3] += a * DT
    x[:, :3] += v[:, :3] * DT
    return {"x": x.astype(np.float32), "v": v.astype(np.float32)}


@pytest.mark.parametrize("n", [N, CHECK_ALL + 904])
def test_check_passes_the_rounded_reference_and_fails_wrong_steps(n):
    c = cell("opencl:x:y", "naive", n=n)
    inputs = NBODY.make_inputs(c.p, np.random.default_rng(SEED))
    ref = NBODY.reference(c.p, inputs)
    good = reference_step(inputs)
    assert NBODY.check(c, inputs, ref, good, {"serial_chain": n}).ok
    i = int(ref["index"][len(ref["index"]) // 2])  # a body the reference holds
    unchecked = int(np.setdiff1d(np.arange(n), ref["index"])[0]) if ref["index"].size < n else i
    wrongs = {
        "a NaN": ("x", (i, 1), np.nan),
        # away from zero: v (1 + 1e-4) + 1e-6 nearly cancels for a small negative v (at v = -3.3e-4 the
        # shift was 9.7e-7, inside that body's bound of 1.9e-6: a fresh clone on a Zen 5 host failed)
        "a velocity off by 1e-4": ("v", (i, 0), good["v"][i, 0] + np.copysign(abs(good["v"][i, 0]) * 1e-4 + 1e-5,
                                                                             good["v"][i, 0])),
        "a mass changed": ("x", (i, 3), good["x"][i, 3] * 2),
        "x' not x + v' dt at a body the reference skips": ("x", (unchecked, 2), good["x"][unchecked, 2] + 1e-4),
        "w of v written": ("v", (i, 3), 1.0),
    }
    for what, (name, at, value) in wrongs.items():
        bad = {k: a.copy() for k, a in good.items()}
        bad[name][at] = value
        assert not NBODY.check(c, inputs, ref, bad, {"serial_chain": n}).ok, what
    short = {"x": good["x"][:-1], "v": good["v"]}
    assert not NBODY.check(c, inputs, ref, short, {"serial_chain": n}).ok
    # a kernel that skipped the last tile (the tail bodies' pull missing) is caught too
    tail = {"x": inputs["x"].copy()}
    tail["x"][-7:, 3] = 0.0
    a_short, _ = accelerations(tail["x"])
    skipped = {k: a.copy() for k, a in good.items()}
    skipped["v"][:, :3] = (inputs["v"][:, :3] + a_short * DT).astype(np.float32)
    skipped["x"][:, :3] = (inputs["x"][:, :3] + skipped["v"][:, :3].astype(np.float64) * DT).astype(np.float32)
    assert not NBODY.check(c, inputs, ref, skipped, {"serial_chain": n}).ok


# ---- geometry -----------------------------------------------------------------------------------
@pytest.mark.parametrize("variant, extra", [("naive", {}), ("tiled-local", {}),
                                            ("tiled-unrolled", {"unroll": 8, "bodies_per_item": 2})])
@pytest.mark.parametrize("n", [1, 77, 65536, 300001])
def test_chunks_cover_every_body_within_the_loop_limit(variant, extra, n):
    pl = geometry.plan(cell("glsl:mesa:llvmpipe", variant, n=n, **extra))
    chunks = geometry.j_chunks(pl, 65535)
    assert chunks[0][0] == 0 and chunks[-1][1] == n
    assert all(a[1] == b[0] for a, b in zip(chunks, chunks[1:]))
    assert all(begin % (pl.tile or 1) == 0 for begin, _ in chunks)  # whole tiles until the last
    assert all(geometry.loop_iterations(pl, end - begin) <= 65535 for begin, end in chunks)
    assert geometry.j_chunks(pl, None) == [(0, n)]


def test_plan_skips_what_the_kernels_cannot_take():
    for extra, words in (({"bodies_per_item": 3}, "vector"), ({"unroll": 3}, "doubling"),
                         ({"unroll": 32, "local_size": 48}, "does not divide")):
        with pytest.raises(Skip, match=words):
            geometry.plan(cell("opencl:x:y", "tiled-unrolled", n=100, **extra))
    pl = geometry.plan(cell("opencl:x:y", "tiled-unrolled", n=1000, local_size=32, bodies_per_item=8))
    assert (pl.block, pl.groups, pl.serial_chain) == (256, 4, 1000)
    assert NBODY.traffic(cell("opencl:x:y", "naive", n=1000)).flops == 20 * 1000 * 1000
