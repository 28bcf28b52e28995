"""particles: one step of every variant and layout against the float64 reference on every kernel
backend present, determinism of the gather variants, neighbour counts of the grid variants equal to
brute force (device outputs), momentum conservation with the external parts off, overflow reported,
walls and collider exercised, the grid build itself, and the simulation interface.

A backend that is not available here is skipped with its reason (gpgpu.backends.availability)."""

from __future__ import annotations

import functools
import importlib

import numpy as np
import pytest
from conftest import open_all

from gpgpu import backends, workloads
from gpgpu.workloads.particles import model as M
from gpgpu.workloads.particles.geometry import Plan
from gpgpu.workloads.spec import Cell

KERNEL_BACKENDS = ("opencl", "glsl", "warp")
GRID_VARIANTS = ("atomic-cells", "sorted-grid")
KERNEL_VARIANTS = ("brute-force", *GRID_VARIANTS)
SPEC = workloads.get("particles")
LOCAL = 64


@functools.cache
def availability(backend: str) -> str | None:
    return backends.availability(backend)


def device_of(backend: str):
    reason = availability(backend)
    if reason is not None:
        pytest.skip(f"{backend}: {reason}")
    for slug, device in open_all().items():
        if slug.split(":")[0] == backend:
            return device
    pytest.skip(f"{backend}: no device opened (GPGPU_TEST_BACKENDS leaves it out)")


def inputs_for(n: int, seed: int = 11) -> dict[str, np.ndarray]:
    return SPEC.make_inputs({"n": n}, np.random.default_rng(seed))


def stepper(backend: str, variant: str, model: M.Model, layout: str = "aos", capacity: int = 16,
            reorder: bool = True, counts: bool = False, x: np.ndarray | None = None):
    device = device_of(backend)
    impl = importlib.import_module(f"gpgpu.workloads.particles.{backend}")
    pl = Plan(variant, model, layout == "soa", LOCAL, capacity, reorder, counts)
    return device, impl.make_stepper(device, pl, x)


def step_once(backend: str, variant: str, x: np.ndarray, v: np.ndarray, model: M.Model | None = None,
              **options) -> dict[str, np.ndarray]:
    model = model or M.Model(len(x))
    device, st = stepper(backend, variant, model, x=x, **options)
    dst = st.state()
    st.poison(dst)
    st.enqueue(st.upload(x, v), dst)
    device.synchronize()
    return st.read(dst)


@pytest.mark.parametrize("backend", KERNEL_BACKENDS)
@pytest.mark.parametrize("variant, reorder", [("brute-force", True), ("atomic-cells", True),
                                              ("sorted-grid", True), ("sorted-grid", False)])
@pytest.mark.parametrize("layout", ["aos", "soa"])
@pytest.mark.parametrize("n", [1000, 4099])
def test_one_step_matches_float64(backend, variant, reorder, layout, n):
    inputs = inputs_for(n)
    model = M.Model(n)
    out = step_once(backend, variant, inputs["x"], inputs["v"], model, layout=layout, reorder=reorder)
    ref = M.reference_step(inputs["x"], inputs["v"], model)
    assert int(out["overflow"][0]) == 0
    result = M.compare(out["x"], out["v"], ref, model)
    assert result.ok, result.detail
    assert np.isfinite(out["x"]).all() and np.isfinite(out["v"]).all()
    assert (np.abs(out["x"]) <= model.limit).all(), "a particle outside the walls"


@pytest.mark.parametrize("n", [1, 1000, 4099])
def test_numpy_library_step(n):
    from gpgpu.workloads.particles import numpy as library

    inputs = inputs_for(n)
    model = M.Model(n)
    x1, v1 = library.step(inputs["x"], inputs["v"], model)
    result = M.compare(x1, v1, M.reference_step(inputs["x"], inputs["v"], model), model)
    assert result.ok, result.detail


@pytest.mark.parametrize("backend", KERNEL_BACKENDS)
@pytest.mark.parametrize("variant, reorder", [("brute-force", True), ("sorted-grid", True), ("sorted-grid", False)])
def test_gather_variants_are_bit_deterministic(backend, variant, reorder):
    inputs = inputs_for(4099, seed=3)
    device, st = stepper(backend, variant, M.Model(4099), reorder=reorder, x=inputs["x"])
    src, runs = st.upload(inputs["x"], inputs["v"]), []
    for _ in range(3):
        dst = st.state()
        st.poison(dst)
        st.enqueue(src, dst)
        device.synchronize()
        runs.append(st.read(dst))
    for later in runs[1:]:
        for key in ("x", "v"):
            assert np.array_equal(runs[0][key].view(np.uint32), later[key].view(np.uint32)), key


@pytest.mark.parametrize("backend", KERNEL_BACKENDS)
def test_sorted_grid_reorder_changes_no_bit(backend):
    """reorder=yes and no visit the same neighbours in the same order: the same bits."""
    inputs = inputs_for(4099, seed=4)
    a = step_once(backend, "sorted-grid", inputs["x"], inputs["v"], reorder=True)
    b = step_once(backend, "sorted-grid", inputs["x"], inputs["v"], reorder=False)
    assert np.array_equal(a["x"].view(np.uint32), b["x"].view(np.uint32))
    assert np.array_equal(a["v"].view(np.uint32), b["v"].view(np.uint32))


@pytest.mark.parametrize("backend", KERNEL_BACKENDS)
@pytest.mark.parametrize("layout", ["aos", "soa"])
def test_grid_neighbour_counts_equal_brute_force(backend, layout):
    """The kernels' own per-particle contact counts (the write_counts debug output)."""
    inputs = inputs_for(4099, seed=5)
    counts = {variant: step_once(backend, variant, inputs["x"], inputs["v"], layout=layout, counts=True)["counts"]
              for variant in KERNEL_VARIANTS}
    assert counts["brute-force"].sum() > 4099, "the inputs should hold real contacts"
    for variant in GRID_VARIANTS:
        wrong = np.flatnonzero(counts[variant] != counts["brute-force"])
        assert wrong.size == 0, f"{variant}: {wrong.size} counts differ, first {wrong[:5]}"
    exact = M.reference_step(inputs["x"], inputs["v"], M.Model(4099))["neighbours"]
    # float32 and float64 contact decisions may differ only for pairs at 2r within rounding
    assert np.count_nonzero(counts["brute-force"] != exact) <= 4


@pytest.mark.parametrize("backend", KERNEL_BACKENDS)
@pytest.mark.parametrize("variant", KERNEL_VARIANTS)
def test_momentum_conserved_without_external_forces(backend, variant):
    """Gravity, drag, walls and collider off: F_ij = -F_ji, so sum v' = sum v up to each particle's
    rounding: |sum v' - sum v| <= sum_i bound_v_i (model.momentum_bound), per component."""
    n = 4099
    inputs = inputs_for(n, seed=6)
    model = M.Model(n, M.DEFAULT_CONSTANTS.without("gravity", "drag", "walls", "collider"))
    out = step_once(backend, variant, inputs["x"], inputs["v"], model)
    drift = np.abs(out["v"].astype(np.float64).sum(axis=0) - inputs["v"].astype(np.float64).sum(axis=0))
    bound = M.momentum_bound(inputs["x"], inputs["v"], model)
    ref = M.reference_step(inputs["x"], inputs["v"], model)
    impulse = np.abs(ref["v"] - inputs["v"]).sum()  # what the contacts moved: the test is not vacuous
    assert bound < 1e-3 * impulse
    assert (drift <= bound).all(), f"momentum drift {drift} against {bound}"
    assert M.compare(out["x"], out["v"], ref, model).ok


@pytest.mark.parametrize("backend", KERNEL_BACKENDS)
def test_overflow_is_reported(backend):
    n = 4099
    inputs = inputs_for(n)
    out = step_once(backend, "atomic-cells", inputs["x"], inputs["v"], capacity=1)
    assert int(out["overflow"][0]) > 0
    device = device_of(backend)
    cell = Cell("particles", "atomic-cells", device.info.slug,
                (("n", n), ("layout", "aos"), ("local_size", LOCAL), ("capacity", 1)))
    check = SPEC.check(cell, inputs, SPEC.reference(cell.p, inputs), out)
    assert not check.ok
    assert check.detail == f"cell-list overflow: {int(out['overflow'][0])} particles did not fit capacity 1"


def boundary_inputs() -> tuple[np.ndarray, np.ndarray, M.Model]:
    """Particles crossing each of the six walls this step, particles entering the collider (moving
    inward, and one moving outward while inside), and a few touching pairs in the middle."""
    n = 64
    model = M.Model(n)
    lim, r = model.limit, model.radius
    rng = np.random.default_rng(9)
    x = np.zeros((n, 3))
    v = rng.uniform(-0.002, 0.002, (n, 3))
    k = 0
    for axis in range(3):
        for sign in (1, -1):
            x[k] = rng.uniform(-0.3, 0.3, 3)
            x[k, axis] = sign * (lim - 0.002)
            v[k, axis] = sign * 0.01  # dt v = 0.005: across the wall this step
            k += 1
    c, col_r = np.array(model.centre), model.col_r
    for direction in np.eye(3):
        for sign in (1, -1):
            nrm = sign * direction
            x[k] = c + nrm * (col_r + 0.001)
            v[k] = -0.01 * nrm + rng.uniform(-0.001, 0.001, 3)  # inward: into the sphere this step
            k += 1
    diagonal = np.array([1.0, 1.0, 0.0]) / np.sqrt(2.0)
    x[k], v[k] = c + diagonal * (col_r - 0.003), 0.001 * diagonal  # inside, leaving: pushed, not reflected
    k += 1
    grid = np.stack(np.meshgrid(*[np.arange(4)] * 3), axis=-1).reshape(-1, 3)[: n - k]
    x[k:] = (grid - 1.5) * 1.9 * r + np.array([0.0, 0.45, 0.0])  # touching layers, far from everything
    return x.astype(np.float32), v.astype(np.float32), model


@pytest.mark.parametrize("backend", KERNEL_BACKENDS)
@pytest.mark.parametrize("variant", KERNEL_VARIANTS)
def test_walls_and_collider(backend, variant):
    x, v, model = boundary_inputs()
    out = step_once(backend, variant, x, v, model)
    ref = M.reference_step(x, v, model)
    assert ref["ambiguous"].size == 0, "the probes are meant to be clear of every threshold"
    bounced = np.flatnonzero((np.sign(ref["v"]) != np.sign(v)).any(axis=1))
    assert bounced.size >= 12, "every wall and collider probe should bounce"
    result = M.compare(out["x"], out["v"], ref, model)
    assert result.ok, result.detail


def test_reference_step_invariants():
    x, v, model = boundary_inputs()
    ref = M.reference_step(x, v, model)
    assert (np.abs(ref["x"]) <= model.limit).all()
    assert (np.linalg.norm(ref["x"] - np.array(model.centre), axis=1) >= model.col_r * (1 - 1e-12)).all()


@pytest.mark.parametrize("n", [77, 1000, 2500])
def test_grid_pair_finder_equals_brute_force(n):
    x = inputs_for(n)["x"].astype(np.float64)
    model = M.Model(n)
    grid, brute = M.find_pairs(x, model), M.brute_pairs(x, model)
    assert set(zip(*map(np.ndarray.tolist, grid))) == set(zip(*map(np.ndarray.tolist, brute)))
    assert len(grid[0]) > n / 2, "real contacts"  # about 1.05 pairs per particle


@pytest.mark.parametrize("backend", KERNEL_BACKENDS)
def test_sorted_grid_build(backend):
    """build_sorted_grid's order is the stable argsort by cell id (float32 cells, as the kernels
    compute them) and cell_start the cells' offsets, cell_start[G^3] = n."""
    n = 4099
    inputs = inputs_for(n)
    model = M.Model(n)
    device, st = stepper(backend, "sorted-grid", model, x=inputs["x"])
    dst = st.state()
    st.enqueue(st.upload(inputs["x"], inputs["v"]), dst)
    device.synchronize()
    got = st.grid_arrays()
    ids = M.cell_ids(M.cell_coords(inputs["x"], model), model.grid)
    assert np.array_equal(got["order"], np.argsort(ids, kind="stable"))
    start = np.concatenate([[0], np.cumsum(np.bincount(ids, minlength=model.cells))])
    assert np.array_equal(got["cell_start"], start)


@pytest.mark.parametrize("backend", KERNEL_BACKENDS)
@pytest.mark.parametrize("variant", ["sorted-grid", "atomic-cells"])
def test_simulation_twenty_steps(backend, variant):
    from gpgpu.workloads.particles.simulation import simulation

    device = device_of(backend)
    sim = simulation(device, variant, {"n": 1000, "layout": "soa"}, seed=2)
    try:
        first = sim.positions()
        for _ in range(20):
            sim.step()
        device.synchronize()
        x = sim.positions()
        lo, hi = sim.bounds
        assert x.shape == (1000, 3) and x.dtype == np.float32
        assert np.isfinite(x).all()
        assert ((x >= lo + sim.radius * (1 - 1e-6)) & (x <= hi - sim.radius * (1 - 1e-6))).all()
        assert not np.array_equal(x, first), "the particles should have moved"
        assert sim.radius == pytest.approx(M.Model(1000).radius) and sim.name
    finally:
        sim.close()


def test_warp_example_is_example_dems_step_on_our_particles():
    """particles/warp-example runs Warp's own example_dem kernels on the cell's particles: a step
    moves them by the example's integrate (x' = x + v' dt at its dt = 1/3840, exactly), every
    timed step starts again from the cell's state (so two steps after a reset agree bit for bit),
    and the finite state passes the baseline's check while a NaN fails it."""
    device = device_of("warp")
    from gpgpu.workloads.particles import warp as impl

    n = 2000
    cell = Cell("particles", "warp-example", device.info.slug, (("n", n),))
    inputs = inputs_for(n)
    launch = impl.setup_example(cell, device, inputs)  # its setup ran one step from the inputs
    first = launch.outputs()
    launch.reset()
    launch.run()
    device.synchronize()
    again = launch.outputs()
    assert np.array_equal(first["x"], again["x"]) and np.array_equal(first["v"], again["v"])
    assert not np.array_equal(first["v"], inputs["v"]), "gravity and the contacts should act"
    dt = np.float32(1.0 / 60.0 / 64.0)
    assert np.array_equal(first["x"], inputs["x"] + first["v"] * dt)
    assert SPEC.check(cell, inputs, {}, first).ok
    first["x"][3, 1] = np.nan
    assert not SPEC.check(cell, inputs, {}, first).ok
    assert launch.launch_shape["radius"] == pytest.approx(M.Model(n).radius)
