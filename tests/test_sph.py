"""sph: one step of every variant against the float64 reference (density and x', v', which carry
the acceleration) on every kernel backend present, in both scenes and both cell sizes; neighbour
counts of every grid variant equal to brute force's exactly; total mass constant; sum m_i a_i ~ 0
with gravity and walls off; gather variants bit-for-bit deterministic; bucket overflow reported by
name; the shared grid build; a short dam break's density error and front position against the
NumPy step (same model) and Ritter's bound.

A backend that is not available here is skipped with its reason (gpgpu.backends.availability)."""

from __future__ import annotations

import dataclasses
import functools

import numpy as np
import pytest
from conftest import open_all

from gpgpu import backends, workloads
from gpgpu.workloads.spec import Cell
from gpgpu.workloads.sph import model as M
from gpgpu.workloads.sph.geometry import Plan

KERNEL_BACKENDS = ("opencl", "glsl", "warp")
SPEC = workloads.get("sph")
LOCAL = 64
# (variant, reorder, cell, cell_order): every code path of the kernels
PATHS = [("brute-force", True, "h", "row-major"), ("grid-counting", True, "h", "row-major"),
         ("grid-counting", False, "h", "row-major"), ("grid-counting", True, "h/2", "row-major"),
         ("grid-counting", False, "h/2", "row-major"), ("grid-counting", True, "h", "morton"),
         ("grid-counting", False, "h/2", "morton"), ("grid-radix", True, "h", "row-major"),
         ("grid-radix", False, "h/2", "row-major"), ("grid-radix", True, "h/2", "morton"),
         ("atomic-buckets", True, "h", "row-major"), ("atomic-buckets", True, "h/2", "row-major")]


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


def impl_of(backend: str, variant: str):
    impl = SPEC.implementations(backend)
    if impl is None or variant not in impl.IMPLEMENTATIONS:
        pytest.skip(f"sph/{variant} is not written for {backend}")
    return impl


@functools.cache
def inputs_for(n: int, scene: str = "dam-break", seed: int = 11) -> tuple[np.ndarray, np.ndarray]:
    return M.initial_state(M.Model(n, M.SCENE[scene]), np.random.default_rng(seed))


def step_once(backend: str, variant: str, x: np.ndarray, v: np.ndarray, model: M.Model, reorder: bool = True,
              capacity: int = 64, counts: bool = False) -> dict[str, np.ndarray]:
    device = device_of(backend)
    st = impl_of(backend, variant).make_stepper(device, Plan(variant, model, LOCAL, capacity, reorder, counts), x)
    dst = st.state()
    st.poison(dst)
    st.enqueue(st.upload(x, v), dst)
    device.synchronize()
    return st.read(dst)


@pytest.mark.parametrize("backend", KERNEL_BACKENDS)
@pytest.mark.parametrize("variant, reorder, cell, order", PATHS)
@pytest.mark.parametrize("scene", M.SCENES)
@pytest.mark.parametrize("n", [1, 77, 2000])
def test_one_step_matches_float64(backend, variant, reorder, cell, order, scene, n):
    x, v = inputs_for(n, scene)
    model = M.Model(n, M.SCENE[scene], cell, cell_order=order)
    out = step_once(backend, variant, x, v, model, reorder)
    assert int(out["overflow"][0]) == 0
    result = M.compare(x, v, out, M.reference_step(x, v, model), model)
    assert result.ok, result.detail
    assert ((out["x"] >= 0) & (out["x"] <= np.array(model.hi))).all(), "a particle outside the box"


@pytest.mark.parametrize("scene", M.SCENES)
@pytest.mark.parametrize("n", [1, 77, 2000])
def test_numpy_library_step(scene, n):
    from gpgpu.workloads.sph import numpy as library

    x, v = inputs_for(n, scene)
    model = M.Model(n, M.SCENE[scene])
    x1, v1, rho = library.step(x, v, model)
    result = M.compare(x, v, {"x": x1, "v": v1, "rho": rho}, M.reference_step(x, v, model), model)
    assert result.ok, result.detail


def test_check_catches_a_wrong_model():
    """The bounds are tight enough to see viscosity dropped or the pressure sign flipped."""
    from gpgpu.workloads.sph import numpy as library

    x, v = inputs_for(2000)
    model = M.Model(2000)
    ref = M.reference_step(x, v, model)
    for change in ({"mu": 0.0}, {"sign": -1.0}, {"k": 3.3}):
        wrong = M.Model(2000, dataclasses.replace(M.DAM_BREAK, **change))
        x1, v1, rho = library.step(x, v, wrong)
        assert not M.compare(x, v, {"x": x1, "v": v1, "rho": rho}, ref, model).ok, change


@pytest.mark.parametrize("backend", KERNEL_BACKENDS)
@pytest.mark.parametrize("scene", M.SCENES)
def test_grid_neighbour_counts_equal_brute_force(backend, scene):
    """Every grid variant and cell size counts exactly the neighbours (r < h, self included) the
    brute force counts, from the same float32 distances; float64 may differ only at r = h."""
    n = 2000
    x, v = inputs_for(n, scene, seed=5)
    impl = SPEC.implementations(backend)
    paths = [p for p in PATHS if impl is not None and p[0] in impl.IMPLEMENTATIONS]
    counts = {path: step_once(backend, path[0], x, v, M.Model(n, M.SCENE[scene], path[2], cell_order=path[3]),
                              path[1], counts=True)["counts"] for path in paths}
    brute = counts[PATHS[0]]
    assert brute.sum() > 2 * n, "the inputs should hold real neighbours"
    for path, got in counts.items():
        wrong = np.flatnonzero(got != brute)
        assert wrong.size == 0, f"{path}: {wrong.size} counts differ, first {wrong[:5]}"
    exact = M.reference_step(x, v, M.Model(n, M.SCENE[scene]))["count"]
    assert np.count_nonzero(brute != exact) <= 4


@pytest.mark.parametrize("backend", KERNEL_BACKENDS)
@pytest.mark.parametrize("variant, reorder, cell, order", [p for p in PATHS if p[0] != "atomic-buckets"])
def test_gather_variants_are_bit_deterministic(backend, variant, reorder, cell, order):
    n = 2000
    x, v = inputs_for(n, seed=3)
    model = M.Model(n, M.DAM_BREAK, cell, cell_order=order)
    device = device_of(backend)
    st = impl_of(backend, variant).make_stepper(device, Plan(variant, model, LOCAL, 64, reorder), x)
    src, runs = st.upload(x, v), []
    for _ in range(3):
        dst = st.state()
        st.poison(dst)
        st.enqueue(src, dst)
        device.synchronize()
        runs.append(st.read(dst))
    for later in runs[1:]:
        for key in ("x", "v", "rho"):
            assert np.array_equal(runs[0][key].view(np.uint32), later[key].view(np.uint32)), key


@pytest.mark.parametrize("backend", KERNEL_BACKENDS)
@pytest.mark.parametrize("variant, reorder, order", [
    ("grid-counting", False, "row-major"), ("grid-radix", True, "row-major"), ("grid-radix", False, "row-major"),
    ("grid-counting", True, "morton"), ("grid-counting", False, "morton"), ("grid-radix", True, "morton")])
def test_sorted_grids_change_no_bit(backend, variant, reorder, order):
    """reorder=yes and no, the radix build against the counting sort's, and Morton cell ids against
    row-major ones visit the same neighbours in the same order (cells by (z, y, x), a cell's
    particles by index: both sorts are stable): the same bits."""
    x, v = inputs_for(2000, seed=4)
    a = step_once(backend, "grid-counting", x, v, M.Model(2000), True)
    b = step_once(backend, variant, x, v, M.Model(2000, cell_order=order), reorder)
    for key in ("x", "v", "rho"):
        assert np.array_equal(a[key].view(np.uint32), b[key].view(np.uint32)), key


@pytest.mark.parametrize("backend", KERNEL_BACKENDS)
@pytest.mark.parametrize("variant", ["brute-force", "grid-counting", "grid-radix", "atomic-buckets"])
def test_momentum_conserved_without_gravity_or_walls(backend, variant):
    """With g = 0 and no walls the pair terms are antisymmetric (m_i a_i = m^2 (p_i + p_j) /
    (2 rho_i rho_j) grad W_ij + viscosity, equal masses): sum_i m a_i = 0 exactly, and the float32
    step may miss it by what its bounds allow: |sum m (v' - v) / dt| <= m sum_i (bound_a_i +
    2 u (|v'_i| + |v_i|) / dt) per component. Not vacuous: that bound is far below sum m |a_i|."""
    n = 2000
    x, v = inputs_for(n, seed=6)
    model = dataclasses.replace(M.Model(n), walls=False, gravity_on=False)
    out = step_once(backend, variant, x, v, model)
    ref = M.reference_step(x, v, model)
    assert M.compare(x, v, out, ref, model).ok
    m = M.DAM_BREAK.mass
    dv = (out["v"].astype(np.float64) - v) / model.dt
    total = np.abs(m * dv.sum(axis=0))
    b = M.bounds(x, v, ref, model)
    speeds = np.linalg.norm(out["v"], axis=1) + np.linalg.norm(v, axis=1)
    bound = m * (b["a"] + 2 * M.U * speeds / model.dt).sum()
    scale = m * np.linalg.norm(ref["a"], axis=1).sum()
    assert bound < 0.05 * scale
    assert (total <= bound).all(), f"sum m a = {total} against {bound}"


@pytest.mark.parametrize("backend", KERNEL_BACKENDS)
def test_total_mass_constant(backend):
    """Mass is the particle count times m: every particle comes out once, none lost or doubled
    (the grid variants read through their orderings), and its density integrates to about the
    column's mass (sum m / rho_i is the fluid's volume, the column's to a few percent)."""
    n = 2000
    x, v = inputs_for(n)
    model = M.Model(n)
    out = step_once(backend, "grid-counting", x, v, model)
    assert out["x"].shape == (n, 3) and np.isfinite(out["x"]).all()
    assert len(np.unique(out["x"].view(np.uint32).reshape(n, 3), axis=0)) == n
    volume = float((M.DAM_BREAK.mass / out["rho"].astype(np.float64)).sum())
    a, H, d = model.layout.column
    assert volume == pytest.approx(a * H * d, rel=0.15)


@pytest.mark.parametrize("backend", KERNEL_BACKENDS)
def test_overflow_is_reported(backend):
    n = 2000
    x, v = inputs_for(n)
    out = step_once(backend, "atomic-buckets", x, v, M.Model(n), capacity=2)
    assert int(out["overflow"][0]) > 0
    device = device_of(backend)
    cell = Cell("sph", "atomic-buckets", device.info.slug,
                (("n", n), ("scene", "dam-break"), ("local_size", LOCAL), ("cell_size", "h"), ("capacity", 2)))
    check = SPEC.check(cell, {"x": x, "v": v}, SPEC.reference(cell.p, {"x": x, "v": v}), out)
    assert not check.ok
    assert check.detail == f"bucket overflow: {int(out['overflow'][0])} particles did not fit capacity 2"


@pytest.mark.parametrize("backend", KERNEL_BACKENDS)
@pytest.mark.parametrize("variant", ["grid-counting", "grid-radix"])
@pytest.mark.parametrize("cell", ["h", "h/2"])
@pytest.mark.parametrize("order", M.CELL_ORDERS)
@pytest.mark.parametrize("n", [1, 2000])
def test_grid_builds(backend, variant, cell, order, n):
    """The shared counting sort's (and grid-radix's) order is the stable argsort by linear cell id
    (float32 cells, as the kernels compute them; row-major or Morton) and cell_start the cells'
    offsets, cell_start[cells] = n. The particles fill the whole box (the dam break's column
    alone leaves the high bits of every Morton id at 0)."""
    model = M.Model(n, M.DAM_BREAK, cell, cell_order=order)
    x = np.random.default_rng(8).uniform(0, model.hi, (n, 3)).astype(np.float32)
    v = np.zeros_like(x)
    device = device_of(backend)
    st = impl_of(backend, variant).make_stepper(device, Plan(variant, model, LOCAL), x)
    dst = st.state()
    st.enqueue(st.upload(x, v), dst)
    device.synchronize()
    got = st.grid_arrays()
    q = np.clip((x * np.float32(model.inv_cell)).astype(np.float32), 0, None)
    c = np.minimum(q, np.array(model.dims, np.float32) - 1).astype(np.int64)
    gx, gy, _ = model.dims
    ids = (c[:, 2] * gy + c[:, 1]) * gx + c[:, 0] if order == "row-major" else morton_ids(c, model.dims)
    assert np.array_equal(got["order"], np.argsort(ids, kind="stable"))
    assert np.array_equal(got["cell_start"], np.concatenate([[0], np.cumsum(np.bincount(ids, minlength=model.cells))]))


def morton_ids(c: np.ndarray, dims: tuple[int, int, int]) -> np.ndarray:
    """Morton ids of cell coordinates (n, 3) on a grid of `dims` cells: bit b of x, y and z in turn,
    b = 0, 1, ..., an axis left out once its cell count's bits (of G - 1) are used up."""
    bits = [(g - 1).bit_length() for g in dims]
    ids, position = np.zeros(len(c), np.int64), 0
    for b in range(max(bits)):
        for axis in range(3):
            if b < bits[axis]:
                ids |= ((c[:, axis] >> b) & 1) << position
                position += 1
    return ids


def dam_statistics(x: np.ndarray, rho: np.ndarray, model: M.Model) -> tuple[float, float]:
    """(front / a: the 99th percentile of x over the column's width, mean |rho - rho0| / rho0)."""
    return float(np.quantile(x[:, 0], 0.99) / model.layout.column[0]), \
        float(np.mean(np.abs(rho.astype(np.float64) - model.rho0)) / model.rho0)


@functools.cache
def numpy_dam_break(n: int, steps: int) -> tuple[float, float]:
    from gpgpu.workloads.sph import numpy as library

    model = M.Model(n)
    x, v = inputs_for(n, seed=1)
    for _ in range(steps):
        x, v, rho = library.step(x, v, model)
    return dam_statistics(x, rho, model)


@pytest.mark.parametrize("backend", KERNEL_BACKENDS)
def test_short_dam_break(backend):
    """60 steps (0.15 s) of the dam break at n = 1000: the front has left the column and stays
    behind Ritter's ideal shallow-water front a + 2 sqrt(g H) t; the front and the mean density error
    agree with the NumPy step's (the same model, another summation order: trajectories diverge,
    statistics do not) within 5 % of a and 0.03. Kelager's k = 3 makes a very compressible
    fluid: the mean density error at 0.15 s is tens of percent (the band below states it)."""
    from gpgpu.workloads.sph.simulation import Simulation

    n, steps = 1000, 60
    device = device_of(backend)
    impl_of(backend, "grid-counting")
    sim = Simulation(device, "grid-counting", {"n": n}, seed=1, model=M.Model(n))
    try:
        for _ in range(steps):
            sim.step()
        state = sim.state()
    finally:
        sim.close()
    model = M.Model(n)
    front, err = dam_statistics(state["x"], state["rho"], model)
    a, H, _ = model.layout.column
    ritter = (a + 2 * np.sqrt(9.82 * H) * steps * model.dt) / a
    assert 1.0 < front < ritter, (front, ritter)
    assert 0.05 < err < 0.6, err
    ref_front, ref_err = numpy_dam_break(n, steps)
    assert front == pytest.approx(ref_front, abs=0.05)
    assert err == pytest.approx(ref_err, abs=0.03)


def test_simulation_interface_on_the_host():
    from gpgpu.workloads.sph.simulation import simulation

    sim = simulation(None, "library", {"n": 300}, seed=2)
    first = sim.positions()
    for _ in range(3):
        sim.step()
    x = sim.positions()
    lo, hi = sim.bounds
    assert x.shape == (300, 3) and x.dtype == np.float32 and np.isfinite(x).all()
    assert ((x >= lo) & (x <= hi)).all() and not np.array_equal(x, first)
    assert sim.radius > 0 and sim.name


def test_warp_example_is_the_same_model():
    """Warp's own example_sph, one substep at n = 2000 from its own lattice: its densities and
    accelerations equal our float64 reference of the warp-example scene on its positions (the
    same constants and its pressure sign, -1 x Müller's), so the two compare on the same work."""
    device = device_of("warp")
    import warp as wp

    from gpgpu.workloads.sph import warp as impl

    n = 2000
    cell = Cell("sph", "warp-example", device.info.slug, (("n", n), ("scene", "warp-example")))
    mod = impl.example_module()
    x0 = wp.empty(n, dtype=wp.vec3, device=device.dev)
    wp.launch(mod.initialize_particles, dim=n, inputs=[x0, 0.8, 80.0, 80.0, 80.0], device=device.dev)
    x0 = x0.numpy().astype(np.float32)
    launch = impl.setup_example(cell, device, {})  # its setup already ran one substep from x0
    out = launch.outputs()
    assert out["x"].shape == (n, 3) and np.isfinite(out["x"]).all()
    assert SPEC.check(cell, {}, {}, out).ok
    model = M.Model(n, M.WARP_EXAMPLE)
    ref = M.reference_step(x0, np.zeros_like(x0), model)
    ex_state = impl.last_example
    rho, a = ex_state.rho.numpy(), ex_state.a.numpy()
    assert np.allclose(rho, ref["rho"], rtol=1e-5)
    scale = np.abs(ref["a"] - np.array(model.gravity)).max()
    assert scale > 1e-3, "the pressure forces should act"
    assert np.abs(a - ref["a"]).max() <= 1e-4 * scale + 1e-6
    flipped = M.reference_step(x0, np.zeros_like(x0), M.Model(n, dataclasses.replace(M.WARP_EXAMPLE, sign=1.0)))
    assert np.abs(a - flipped["a"]).max() > 0.1 * scale, "Müller's sign would differ"
