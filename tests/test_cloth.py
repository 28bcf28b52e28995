"""cloth: the model is benchmark_cloth's (its spring list, transcribed from benchmark_cloth.py);
every kernel variant on every available kernel backend matches the float64 reference after one
substep and after one frame; the gathers are bit-for-bit reproducible; pinned particles never move;
with no gravity and no pins the forces sum to zero within the rounding of their sums; sixty
frames stay within 1e-3 of the cloth's size of the reference; the NumPy baseline is warp's own
benchmark_cloth_numpy.py, bit for bit; `gpgpu simulate cloth` renders frames.

Backends that are not available here skip (gpgpu.backends.availability says why)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from conftest import open_all

from gpgpu import backends, cli, workloads
from gpgpu.errors import Skip
from gpgpu.workloads.cloth import gravity_reference, model
from gpgpu.workloads.spec import Cell

SPEC = workloads.get("cloth")
KERNEL_VARIANTS = ["gather-csr", "stencil", "stencil-local", "scatter-atomic"]
GATHERS = ["gather-csr", "stencil", "stencil-local"]
KERNEL_BACKENDS = ["opencl", "glsl", "warp"]
U = 2.0**-24


def device_of(backend: str):
    reason = backends.availability(backend)
    if reason:
        pytest.skip(f"{backend}: {reason}")
    found = [d for slug, d in open_all().items() if slug.split(":")[0] == backend]
    if not found:
        pytest.skip(f"{backend} has no device here")
    return found[0]


def params_of(variant: str, **given) -> dict:
    params = {a: SPEC.axes[a].default[0] for a in SPEC.variant_axes(variant)}
    params.update({"dim": 17, "local_size": 64, "group": "8x8"})
    params.update({k: v for k, v in given.items() if k in params})
    return params


def prepare(backend: str, variant: str, inputs: dict | None = None, **given):
    """(cell, inputs, Launch, carry) of one cell; a Skip skips the test with its reason."""
    device = device_of(backend)
    params = params_of(variant, **given)
    cell = Cell("cloth", variant, device.info.slug, tuple(params.items()))
    inputs = SPEC.make_inputs(params, None) if inputs is None else inputs
    impl = SPEC.implementations(backend)
    try:
        SPEC.setup_for(variant, backend)  # raises Skip for a variant the backend declares unsupported
        launch, carry = impl.prepare(cell, device, inputs)
    except Skip as skip:
        pytest.skip(skip.reason)
    return cell, inputs, launch, carry, device


def run_once(launch, device) -> dict:
    launch.run()
    device.synchronize()
    return launch.outputs()


# ---- the model ------------------------------------------------------------------------------
def benchmark_springs(dim: int) -> tuple[list, list]:
    """benchmark_cloth.Cloth's spring loops, transcribed (pairs, rest lengths in float32)."""
    positions = [np.array((0.1 * x, 0.0, 0.1 * y)) for y in range(dim) for x in range(dim)]
    pairs, lengths = [], []

    def spring(i, j):
        pairs.append((i, j))
        lengths.append(np.float32(np.linalg.norm(positions[i] - positions[j])))

    for y in range(dim):
        for x in range(dim):
            i = y * dim + x
            if x > 0:
                spring(i, y * dim + x - 1)
            if x > 1:
                spring(i, y * dim + x - 2)
            if y > 0 and x < dim - 1:
                spring(i, (y - 1) * dim + x + 1)
            if y > 0 and x > 0:
                spring(i, (y - 1) * dim + x - 1)
    for x in range(dim):
        for y in range(dim):
            i = y * dim + x
            if y > 0:
                spring(i, (y - 1) * dim + x)
            if y > 1:
                spring(i, (y - 2) * dim + x)
    return pairs, lengths


@pytest.mark.parametrize("dim", [3, 4, 9, 32])
def test_springs_are_the_benchmarks_in_its_order(dim):
    pairs, kinds = model.springs(dim)
    want_pairs, want_lengths = benchmark_springs(dim)
    assert [tuple(p) for p in pairs.tolist()] == want_pairs
    assert np.array_equal(model.rest_lengths(kinds), np.array(want_lengths, np.float32))
    assert len(pairs) == model.spring_count(dim)


@pytest.mark.parametrize("dim", [3, 17])
def test_csr_holds_every_spring_at_both_ends_in_ascending_order(dim):
    pairs, kinds = model.springs(dim)
    rows, cols, csr_kinds = model.csr(dim)
    springs = {(int(i), int(j), int(k)) for (i, j), k in zip(pairs, kinds)}
    both = springs | {(j, i, k) for i, j, k in springs}
    owners = np.repeat(np.arange(dim * dim), np.diff(rows))
    assert set(zip(owners.tolist(), cols.tolist(), csr_kinds.tolist())) == both
    assert len(cols) == 2 * len(pairs) and np.diff(rows).max() <= model.MAX_DEGREE
    for i in range(dim * dim):
        assert np.all(np.diff(cols[rows[i]:rows[i + 1]].astype(int)) > 0)


def test_the_initial_state_hangs_from_its_pins_and_touches_the_sphere():
    x, v = model.initial_state(32, True)
    flat, _ = model.flat_state(32)
    pins = model.pinned(32)
    assert np.array_equal(x[pins], flat[pins]) and not np.any(v[pins])
    assert x[:, 1].min() < -0.01  # it fell
    centre, radius = model.sphere(32)
    dist = np.linalg.norm(x[:, :3] - centre, axis=1)
    assert np.count_nonzero(dist < radius * (1 + 1e-5)) >= 4  # a patch lies on the sphere
    f = model.forces64(model.to_grid(x, 32), model.to_grid(v, 32), 32)
    assert np.abs(f).max() > 1.0  # the springs are stretched: nonzero forces


# ---- every variant against the reference ------------------------------------------------------
@pytest.mark.parametrize("backend", KERNEL_BACKENDS)
@pytest.mark.parametrize("variant", KERNEL_VARIANTS)
@pytest.mark.parametrize("dim, substeps", [(17, 1), (32, 16)])
def test_variant_matches_the_float64_reference(backend, variant, dim, substeps):
    cell, inputs, launch, _, device = prepare(backend, variant, dim=dim, substeps=substeps)
    check = SPEC.check(cell, inputs, SPEC.reference(cell.p, inputs), run_once(launch, device))
    print(f"{backend} {variant} dim={dim} substeps={substeps}: {check.detail}")
    assert check.ok, check.detail


CODE_PATHS = [{"fusion": "split"}, {"layout": "soa"}, {"launch": "replay"}, {"collider": "sphere"},
              {"collider": "sphere", "layout": "soa", "fusion": "split"}]


@pytest.mark.parametrize("backend", KERNEL_BACKENDS)
@pytest.mark.parametrize("variant", ["gather-csr", "stencil-local", "scatter-atomic"])
@pytest.mark.parametrize("path", CODE_PATHS, ids=lambda p: "-".join(f"{k}={v}" for k, v in p.items()))
def test_every_code_path_matches_the_reference(backend, variant, path):
    if variant == "scatter-atomic" and path.get("fusion") == "split":
        pytest.skip("scatter is always split: the axis is not its")
    cell, inputs, launch, _, device = prepare(backend, variant, dim=17, substeps=16, **path)
    check = SPEC.check(cell, inputs, SPEC.reference(cell.p, inputs), run_once(launch, device))
    assert check.ok, check.detail


# ---- determinism, pins, the force balance ----------------------------------------------------
@pytest.mark.parametrize("backend", KERNEL_BACKENDS)
@pytest.mark.parametrize("variant", GATHERS)
def test_gathers_are_bit_reproducible(backend, variant):
    cell, inputs, launch, _, device = prepare(backend, variant, dim=32, substeps=16, collider="sphere")
    first = run_once(launch, device)
    again = run_once(launch, device)
    _, _, fresh, _, _ = prepare(backend, variant, dim=32, substeps=16, collider="sphere")
    third = run_once(fresh, device)
    for name in ("x", "v"):
        assert np.array_equal(first[name].view(np.uint32), again[name].view(np.uint32))
        assert np.array_equal(first[name].view(np.uint32), third[name].view(np.uint32))


@pytest.mark.parametrize("backend", KERNEL_BACKENDS)
@pytest.mark.parametrize("variant", KERNEL_VARIANTS)
def test_pinned_particles_never_move(backend, variant):
    cell, inputs, launch, carry, device = prepare(backend, variant, dim=17, substeps=16)
    for _ in range(3):
        launch.run()
        carry()
    out = run_once(launch, device)
    pins = model.pinned(17)
    assert np.array_equal(out["x"][pins].view(np.uint32), inputs["x"][pins].view(np.uint32))
    assert np.array_equal(out["v"][pins].view(np.uint32), inputs["v"][pins].view(np.uint32))
    assert np.count_nonzero(np.any(out["x"] != inputs["x"], axis=1)) == 17 * 17 - len(pins)


def jittered(dim: int, seed: int = 5) -> dict:
    """No pins (every inverse mass 10), positions jittered by 2 % of the spacing, at rest, no gravity."""
    x, v = model.flat_state(dim)
    x[:, 3] = model.INV_MASS
    x[:, :3] += np.random.default_rng(seed).normal(0.0, 0.02 * model.SPACING, (dim * dim, 3)).astype(np.float32)
    return {"x": x, "v": v, "gravity": 0.0}


def spring_magnitudes(x: np.ndarray, v: np.ndarray, dim: int) -> np.ndarray:
    """sum over i of sum over i's springs of |f_s| per component (float64): the scale of the sums."""
    pairs, kinds = model.springs(dim)
    xi, xj = x[pairs[:, 0], :3].astype(np.float64), x[pairs[:, 1], :3].astype(np.float64)
    vi, vj = v[pairs[:, 0], :3].astype(np.float64), v[pairs[:, 1], :3].astype(np.float64)
    d = xi - xj
    length = np.linalg.norm(d, axis=1)
    d /= length[:, None]
    s = model.KE * (length - model.rest_lengths(kinds)) + model.KD * np.sum(d * (vi - vj), axis=1)
    return 2 * np.abs(d * s[:, None]).sum(0)  # each spring enters two particles' sums


@pytest.mark.parametrize("backend", KERNEL_BACKENDS)
@pytest.mark.parametrize("variant", KERNEL_VARIANTS)
def test_forces_sum_to_zero_without_gravity_or_pins(backend, variant):
    """f_s(j, i) = -f_s(i, j) bit for bit, so only the rounding of each particle's sum of at most
    12 terms (gamma_12 of its magnitudes) and of v' = f w dt (2 u) is left: from the device's own
    velocities after one substep from rest, |sum f| <= (12 + 4) u sum_i sum_s |f_s| per component."""
    dim = 17
    inputs = jittered(dim)
    cell, inputs, launch, _, device = prepare(backend, variant, inputs=inputs, dim=dim, substeps=1)
    out = run_once(launch, device)
    w, dt = np.float64(np.float32(model.INV_MASS)), np.float64(np.float32(model.DT))
    total = out["v"][:, :3].astype(np.float64).sum(0) / (w * dt)
    scale = spring_magnitudes(inputs["x"], inputs["v"], dim)
    bound = (model.MAX_DEGREE + 4) * U * scale
    print(f"{backend} {variant}: sum f = {total}, bound {bound} (scale {scale})")
    assert np.all(np.abs(total) <= bound), (total, bound)
    assert np.abs(out["v"][:, :3]).max() > 1e-3  # the forces were not all zero


# ---- sixty frames ---------------------------------------------------------------------------
@pytest.mark.parametrize("backend", KERNEL_BACKENDS)
@pytest.mark.parametrize("variant", ["gather-csr", "stencil", "scatter-atomic"])
def test_sixty_frames_stay_within_a_thousandth_of_the_cloth(backend, variant):
    dim, frames = 16, 60
    cell, inputs, launch, carry, device = prepare(backend, variant, dim=dim, substeps=16, collider="sphere")
    for _ in range(frames - 1):
        launch.run()
        carry()
    out = run_once(launch, device)
    x, _ = model.advance64(inputs["x"], inputs["v"], dim, frames * model.SUBSTEPS, model.sphere(dim))
    err = np.abs(out["x"][:, :3] - x).max()
    print(f"{backend} {variant}: 60 frames, max |dx| = {err:.3g} = {err / model.side(dim):.3g} of the cloth")
    assert err <= 1e-3 * model.side(dim)


# ---- the baselines --------------------------------------------------------------------------
def test_numpy_library_is_warps_benchmark_cloth_numpy_bit_for_bit():
    params = params_of("library", dim=17, substeps=16)
    inputs = SPEC.make_inputs(params, None)
    got = {}
    for variant in ("library", "warp-example"):
        cell = Cell("cloth", variant, "numpy:cpu", tuple(params.items()))
        try:
            launch = SPEC.setup_for(variant, "numpy")(cell, None, inputs)
        except Skip as skip:
            pytest.skip(skip.reason)
        launch.reset()
        launch.run()
        got[variant] = launch.outputs()
        assert SPEC.check(cell, inputs, SPEC.reference(params, inputs), got[variant]).ok
    for name in ("x", "v"):
        assert np.array_equal(got["library"][name], got["warp-example"][name])


def test_warp_benchmark_script_runs_as_its_simulate_at_its_own_gravity():
    """cloth/warp-example on Warp is benchmark_cloth_warp.py's WpIntegrator: the timed frame (its
    launches without the read-back) equals its own simulate() bit for bit (warp:cpu's atomics run
    in order), and it is checked against a reference at its built-in g = -9.81, which it matches
    far closer than ours at -9.8."""
    device = device_of("warp")
    params = params_of("warp-example", dim=17, substeps=16)
    inputs = SPEC.make_inputs(params, None)
    cell = Cell("cloth", "warp-example", device.info.slug, tuple(params.items()))
    try:
        launch = SPEC.setup_for("warp-example", "warp")(cell, device, inputs)
    except Skip as skip:
        pytest.skip(skip.reason)
    launch.reset()
    timed = run_once(launch, device)
    launch.reset()
    launch.end_to_end()
    whole = launch.outputs()
    for name in ("x", "v"):
        assert np.array_equal(timed[name], whole[name])
    reference = SPEC.reference(params, inputs)
    assert timed["gravity"] == -9.81 and SPEC.check(cell, inputs, reference, timed).ok
    own_g = gravity_reference(params, inputs, reference, -9.81)
    vy = timed["v"][:, 1]
    # 0.01 m/s^2 over a frame (1/60 s) is 1.7e-4 m/s of every free particle's vertical velocity:
    # inside the bound, but plain beside the rounding against the reference at the script's own g
    assert np.median(np.abs(vy - own_g["v"][:, 1])) < 0.01 * np.median(np.abs(vy - reference["v"][:, 1]))


def test_jax_benchmark_script_is_run_as_shipped():
    """benchmark_cloth_jax.py's JxIntegrator reads Array.device_buffer, gone from current jax: the
    cell is skipped with the script's own error, not replaced by a fixed copy of it."""
    device = device_of("jax")
    import jax.numpy as jnp

    params = params_of("warp-example", dim=8, substeps=16)
    inputs = SPEC.make_inputs(params, None)
    cell = Cell("cloth", "warp-example", device.info.slug, tuple(params.items()))
    setup = SPEC.setup_for("warp-example", "jax")
    if hasattr(jnp.zeros(1), "device_buffer"):  # an old jax: the script runs, and its check must fail
        launch = setup(cell, device, inputs)
        launch.reset()
        launch.run()
        assert not SPEC.check(cell, inputs, SPEC.reference(params, inputs), launch.outputs()).ok
    else:
        with pytest.raises(Skip, match="device_buffer"):
            setup(cell, device, inputs)


# ---- gpgpu simulate ------------------------------------------------------------------------
def test_simulate_cloth_renders_frames(tmp_path, capsys):
    from gpgpu.commands import render_points

    reason = render_points.availability()
    if reason:
        pytest.skip(f"no OpenGL through EGL here: {reason}")
    if not any(backends.availability(b) is None for b in backends.KERNEL_BACKENDS):
        pytest.skip("no kernel backend is available here")
    code = cli.main(["simulate", "cloth", "--frames", "3", "--out", str(tmp_path), "--size", "160x120"])
    captured = capsys.readouterr()
    assert code == 0, captured.err
    meta = json.loads((tmp_path / "simulate.json").read_text())
    assert meta["status"] == "complete" and meta["frames_written"] == 3 and meta["steps"] == 2
    dim = meta["params"]["dim"]
    assert meta["render"]["kind"] == "mesh" and meta["triangles"] == 2 * (dim - 1) ** 2
    assert meta["points"] == dim * dim and meta["nonfinite_positions"] == 0
    assert all((tmp_path / f"frame_{i:04d}.png").exists() for i in range(3))


# ---- xpbd -----------------------------------------------------------------------------------
@pytest.mark.parametrize("dim", [3, 4, 5, 17, 32])
def test_xpbd_colouring_holds_every_spring_once_and_no_colour_shares_a_particle(dim):
    pairs, kinds, offsets = model.colouring(dim)
    again = model._colouring.__wrapped__(dim)  # deterministic: computed afresh, the same arrays
    assert all(np.array_equal(a, b) for a, b in zip((pairs, kinds, offsets), again))
    want_pairs, want_kinds = model.springs(dim)
    def as_set(p, k):
        return sorted((min(i, j), max(i, j), int(kind)) for (i, j), kind in zip(p.tolist(), k.tolist()))

    assert as_set(pairs, kinds) == as_set(want_pairs, want_kinds)
    assert offsets[0] == 0 and offsets[-1] == len(pairs) and np.all(np.diff(offsets) > 0)
    assert len(offsets) - 1 <= 16
    for c in range(len(offsets) - 1):
        ends = pairs[offsets[c]:offsets[c + 1]].reshape(-1)
        assert len(np.unique(ends)) == len(ends), f"colour {c} touches a particle twice"


def test_xpbd_reference_is_sequential_gauss_seidel():
    """The vectorised colour update equals projecting the springs one by one in colour order."""
    dim = 6
    x0, v0 = model.initial_state(dim, False)
    px, pv = model.xpbd_advance64(x0, v0, dim, 2)
    w = x0[:, 3].astype(np.float64)
    x, v = x0[:, :3].astype(np.float64), v0[:, :3].astype(np.float64)
    pairs, kinds, _ = model.colouring(dim)
    for _ in range(2):
        vp = v + np.array([0.0, model.GRAVITY * model.DT, 0.0]) * (w > 0)[:, None]
        p = x + vp * model.DT * (w > 0)[:, None]
        for (i, j), kind in zip(pairs, kinds):
            d = p[i] - p[j]
            length = np.linalg.norm(d)
            lam = -(length - model.REST[kind]) / (w[i] + w[j] + model.ALPHA / model.DT ** 2)
            p[i] += w[i] * lam * d / length
            p[j] -= w[j] * lam * d / length
        v = np.where((w > 0)[:, None], (p - x) / model.DT, v)
        x = p
    assert np.allclose(px, x, rtol=0, atol=1e-12) and np.allclose(pv, v, rtol=0, atol=1e-8)


XPBD_PATHS = [{}, {"layout": "soa"}, {"launch": "replay"}, {"collider": "sphere"}]


@pytest.mark.parametrize("backend", KERNEL_BACKENDS)
@pytest.mark.parametrize("dim, substeps, path", [(17, 1, {}), (32, 16, {})] + [(17, 16, p) for p in XPBD_PATHS[1:]],
                         ids=lambda p: "-".join(f"{k}={v}" for k, v in p.items()) if isinstance(p, dict) else str(p))
def test_xpbd_matches_its_float64_reference(backend, dim, substeps, path):
    cell, inputs, launch, _, device = prepare(backend, "xpbd", dim=dim, substeps=substeps, **path)
    check = SPEC.check(cell, inputs, SPEC.reference(cell.p, inputs), run_once(launch, device))
    print(f"{backend} xpbd dim={dim} substeps={substeps} {path}: {check.detail}")
    assert check.ok, check.detail


@pytest.mark.parametrize("backend", KERNEL_BACKENDS)
def test_xpbd_is_bit_reproducible_and_keeps_its_pins(backend):
    cell, inputs, launch, carry, device = prepare(backend, "xpbd", dim=32, substeps=16, collider="sphere")
    first = run_once(launch, device)
    again = run_once(launch, device)
    _, _, fresh, _, _ = prepare(backend, "xpbd", dim=32, substeps=16, collider="sphere")
    third = run_once(fresh, device)
    for name in ("x", "v"):
        assert np.array_equal(first[name].view(np.uint32), again[name].view(np.uint32))
        assert np.array_equal(first[name].view(np.uint32), third[name].view(np.uint32))
    for _ in range(3):
        launch.run()
        carry()
    out = run_once(launch, device)
    pins = model.pinned(32)
    assert np.array_equal(out["x"][pins].view(np.uint32), inputs["x"][pins].view(np.uint32))
    assert np.array_equal(out["v"][pins].view(np.uint32), inputs["v"][pins].view(np.uint32))
    assert np.count_nonzero(np.any(out["x"] != inputs["x"], axis=1)) == 32 * 32 - len(pins)


def skipping_colour(colour: int):
    """model.colouring with one colour's springs left out: a Gauss-Seidel sweep that skips it."""
    def colouring(dim):
        pairs, kinds, offsets = model.colouring(dim)
        keep = np.ones(len(pairs), bool)
        keep[offsets[colour]:offsets[colour + 1]] = False
        sizes = np.delete(np.diff(offsets), colour)
        return pairs[keep], kinds[keep], np.concatenate([[0], np.cumsum(sizes)])
    return colouring


@pytest.mark.parametrize("backend", KERNEL_BACKENDS)
@pytest.mark.parametrize("wrong", ["alpha-doubled", "colour-skipped"])
def test_a_wrong_xpbd_fails_the_check(backend, wrong, monkeypatch):
    """The bound catches a real error: the kernels built with twice the compliance, or run with one
    colour's launch left out (the reference unchanged)."""
    import importlib
    import types

    from gpgpu.workloads.cloth import geometry

    device_of(backend)
    impl = importlib.import_module(f"gpgpu.workloads.cloth.{backend}")
    if wrong == "alpha-doubled":
        original = geometry.constants
        doubled = lambda pl: {**original(pl), "ALPHA_TILDE": 2 * model.ALPHA_TILDE}  # noqa: E731
        monkeypatch.setattr(geometry, "constants", doubled)
        if hasattr(impl, "constants"):
            monkeypatch.setattr(impl, "constants", doubled)
    else:
        fake = types.SimpleNamespace(**{k: getattr(model, k) for k in dir(model) if not k.startswith("__")})
        fake.colouring = skipping_colour(15)  # the last colour: anti-diagonal shear, odd x
        monkeypatch.setattr(impl, "model", fake)
    cell, inputs, launch, _, device = prepare(backend, "xpbd", dim=17, substeps=16)
    check = SPEC.check(cell, inputs, SPEC.reference(cell.p, inputs), run_once(launch, device))
    print(f"{backend} xpbd {wrong}: {check.detail}")
    assert not check.ok, check.detail
