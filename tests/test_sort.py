"""sort (particles binned into a uniform grid): every variant on every available backend equals
the stable NumPy sort exactly (order and cell_start) on the awkward cases (one particle, sizes
that are not whole blocks, clustered data, mostly empty and single-cell grids, odd radix widths),
runs are bit-identical, the 27-cell neighbour search over the device's grid finds exactly the
brute-force neighbours, and the check catches a wrong answer. The verify preset's cells run in
tests/test_correctness.py."""

from __future__ import annotations

import secrets

import numpy as np
import pytest
from conftest import open_all

from gpgpu import backends
from gpgpu.errors import Skip
from gpgpu.workloads import get
from gpgpu.workloads.sort import BOX, cell_ids, cell_start_of, geometry, neighbour_counts
from gpgpu.workloads.spec import Cell

SORT = get("sort")
SEED = secrets.randbits(32)
KERNEL_VARIANTS = ("counting", "radix")

# (n, grid, data, local_size, items_per_thread, radix_bits): one particle; not whole blocks with
# crowded cells; mostly empty cells (5003 particles in 64^3 cells); one cell (no radix pass);
# an odd grid with an odd digit width; a wide digit over a small group (256 digits, 16 work-items)
CASES = [
    (1, 16, "uniform", 64, 8, 4),
    (10007, 32, "clustered", 64, 8, 4),
    (5003, 64, "uniform", 64, 8, 3),
    (2000, 1, "clustered", 64, 8, 4),
    (3001, 7, "clustered", 16, 8, 5),
    (4099, 16, "uniform", 16, 8, 8),
]


def params(n, grid, data, local_size=64, items=8, radix_bits=4, variant="radix") -> dict:
    p = {"n": n, "grid": grid, "data": data, "host_memory": "copy"}
    if not SORT.variant(variant).baseline:
        p.update(local_size=local_size, items_per_thread=items)
    if variant == "radix":
        p["radix_bits"] = radix_bits
    return p


def make_cell(slug: str, variant: str, p: dict) -> Cell:
    return Cell("sort", variant, slug, tuple(p.items()))


def run_once(slug: str, variant: str, p: dict, inputs: dict | None = None) -> tuple[dict, dict]:
    """Setup, one launch, the outputs (skips the test where the device says it cannot)."""
    cell = make_cell(slug, variant, p)
    inputs = inputs if inputs is not None else SORT.make_inputs(p, np.random.default_rng(SEED))
    device = open_all()[slug]
    try:
        launch = SORT.setup_for(variant, cell.backend)(cell, device, inputs)
    except Skip as skip:
        pytest.skip(f"{slug} {variant}: {skip.reason}")
    launch.run()
    device.synchronize()
    return launch.outputs(), inputs


def kernel_slugs() -> list[str]:
    return [s for s in open_all() if s.split(":")[0] in backends.KERNEL_BACKENDS]


def variant_cases():
    for slug in kernel_slugs():
        for variant in KERNEL_VARIANTS:
            for case in CASES:
                yield pytest.param(slug, variant, case, id=f"{slug}-{variant}-n{case[0]}-g{case[1]}-{case[2]}")
    for slug in open_all():
        if "library" in SORT.backend_variants(slug.split(":")[0]):
            for case in CASES[:4]:
                yield pytest.param(slug, "library", case, id=f"{slug}-library-n{case[0]}-g{case[1]}-{case[2]}")


@pytest.mark.parametrize("slug, variant, case", list(variant_cases()))
def test_equals_the_stable_numpy_sort(slug, variant, case):
    p = params(*case, variant=variant)
    outputs, inputs = run_once(slug, variant, p)
    check = SORT.check(make_cell(slug, variant, p), inputs, SORT.reference(p, inputs), outputs)
    assert check.ok, f"seed {SEED}: {check.detail}"


@pytest.mark.parametrize("slug", kernel_slugs())
@pytest.mark.parametrize("variant", KERNEL_VARIANTS)
def test_two_runs_are_bit_identical(slug, variant):
    """Crowded cells (the atomics' order differs run to run): the results may not."""
    p = params(20011, 16, "clustered", variant=variant)
    first, inputs = run_once(slug, variant, p)
    second, _ = run_once(slug, variant, p, inputs)
    for name in ("order", "cell_start"):
        assert first[name].tobytes() == second[name].tobytes(), name


@pytest.mark.parametrize("slug", kernel_slugs())
@pytest.mark.parametrize("variant", KERNEL_VARIANTS)
def test_neighbour_counts_through_the_grid_equal_brute_force(slug, variant):
    """What particles and SPH rely on: for a handful of particles, the neighbours within a radius
    found through the 27 cells of the device's grid are exactly the brute-force ones."""
    grid = 16
    p = params(6007, grid, "clustered", variant=variant)
    outputs, inputs = run_once(slug, variant, p)
    pos = inputs["positions"]
    radius = 0.9 * BOX / grid
    queries = np.random.default_rng(SEED).choice(p["n"], 24, replace=False)
    found = neighbour_counts(pos, grid, outputs["order"], outputs["cell_start"], queries, radius)
    xyz = pos[:, :3].astype(np.float64)
    brute = np.array([np.count_nonzero(((xyz - xyz[q]) ** 2).sum(axis=1) <= radius * radius) for q in queries])
    assert found.tolist() == brute.tolist()
    assert brute.max() > 1, "the radius should reach some neighbours"


def test_the_check_catches_wrong_outputs():
    p = params(3001, 8, "clustered", variant="library")
    inputs = SORT.make_inputs(p, np.random.default_rng(SEED))
    ref = SORT.reference(p, inputs)
    cell = make_cell("numpy:cpu", "library", p)
    assert SORT.check(cell, inputs, ref, {k: v.copy() for k, v in ref.items()}).ok
    swapped = ref["order"].copy()
    swapped[[10, 2000]] = swapped[[2000, 10]]
    bad = SORT.check(cell, inputs, ref, {"order": swapped, "cell_start": ref["cell_start"]})
    assert not bad.ok and "order: 2 entries differ" in bad.detail
    # two particles of one cell swapped: the right cells, the unstable order
    cells = cell_ids(inputs["positions"], 8)
    sorted_cells = cells[ref["order"]]
    at = int(np.flatnonzero(sorted_cells[:-1] == sorted_cells[1:])[0])
    unstable = ref["order"].copy()
    unstable[[at, at + 1]] = unstable[[at + 1, at]]
    assert not SORT.check(cell, inputs, ref, {"order": unstable, "cell_start": ref["cell_start"]}).ok
    shifted = ref["cell_start"].copy()
    shifted[5] += 1
    assert not SORT.check(cell, inputs, ref, {"order": ref["order"], "cell_start": shifted}).ok
    assert not SORT.check(cell, inputs, ref, {"order": ref["order"].astype(np.int64),
                                              "cell_start": ref["cell_start"]}).ok
    assert not SORT.check(cell, inputs, ref, {"order": ref["order"][:-1], "cell_start": ref["cell_start"]}).ok


def test_reference_is_the_stable_argsort_and_the_offsets():
    rng = np.random.default_rng(SEED)
    p = params(5000, 4, "clustered", variant="library")
    inputs = SORT.make_inputs(p, rng)
    ref = SORT.reference(p, inputs)
    cells = cell_ids(inputs["positions"], 4)
    assert (cells < 64).all()
    order = ref["order"]
    assert sorted(order.tolist()) == list(range(5000))
    key = cells[order].astype(np.int64) * 5000 + order  # sorted by cell, then by index
    assert (np.diff(key) > 0).all()
    start = ref["cell_start"]
    assert start[0] == 0 and start[-1] == 5000
    for c in (0, 17, 63):
        assert (cells[order[start[c]:start[c + 1]]] == c).all()
    assert cell_start_of(cells, 4).tolist() == start.tolist()


def test_cell_ids_clamp_and_bin_the_box():
    pos = np.array([[-1, -1, -1, 1], [0.999999, 0.999999, 0.999999, 1], [-5, 0, 7, 1], [0, 0, 0, 1],
                    [-0.5, -1, -1, 1]], np.float32)
    assert cell_ids(pos, 4).tolist() == [0, 63, 3 * 16 + 2 * 4 + 0, 2 * 16 + 2 * 4 + 2, 1]


def test_fixup_loop_bound_grows_with_the_crowded_cells():
    cell = make_cell("glsl:x:y", "counting", params(100000, 16, "uniform", 64, 8, variant="counting"))
    pl = geometry.plan(cell, compute_units=2)
    sparse = np.full(16 ** 3, 100000 // 16 ** 3)
    crowded = np.zeros(16 ** 3, np.int64)
    crowded[7] = 100000
    assert geometry.fixup_loop_bound(pl, sparse, cooperative=True) < geometry.fixup_loop_bound(pl, crowded, True)
    assert geometry.fixup_loop_bound(pl, crowded, True) <= geometry.worst_fixup_loop_bound(pl, True)
    assert geometry.bitonic_steps(1, 64) == 0 and geometry.bitonic_steps(128, 64) == 28


def test_loop_limited_glsl_skips_a_counting_fixup_too_long_for_it():
    slug = next((s for s in open_all() if s.startswith("glsl:")), None)
    if slug is None or not open_all()[slug].info.features.get("loop_limit"):
        pytest.skip("no loop-limited GLSL device here")
    p = params(300000, 64, "uniform", 64, 8, variant="counting")
    pos = np.ones((300000, 4), np.float32)
    pos[:, :3] = 0.01  # every particle in one cell: a bitonic sort of 300000 keys by one group
    cell = make_cell(slug, "counting", p)
    with pytest.raises(Skip, match="ends every shader loop"):
        SORT.setup_for("counting", "glsl")(cell, open_all()[slug], {"positions": pos})


@pytest.mark.parametrize("slug", kernel_slugs())
def test_grid_builder_reused_on_new_positions(slug):
    """The host-side builder other workloads call: one builder, two position sets."""
    backend = slug.split(":")[0]
    module = SORT.implementations(backend)
    device = open_all()[slug]
    n, grid = 3001, 8
    rng = np.random.default_rng(SEED)
    try:
        builder = module.GridBuilder(device, n, grid, "radix", 64, 8, 4)
    except Skip as skip:
        pytest.skip(skip.reason)
    for draw in range(2):
        host = SORT.make_inputs(params(n, grid, "clustered"), rng)["positions"]
        buffer = device.input_buffer(host, "copy")
        order, cell_start = builder.enqueue(buffer.arg)
        device.synchronize()
        got = device.download(order, (order.shape[0] if backend == "warp" else n,), np.uint32)[:n]
        want = SORT.reference({"grid": grid}, {"positions": host})
        assert got.tolist() == want["order"].tolist(), f"draw {draw}"
        assert device.download(cell_start, (grid ** 3 + 1,), np.uint32).tolist() == want["cell_start"].tolist()


@pytest.mark.parametrize("case", [CASES[0], CASES[1], CASES[4], CASES[5]], ids=lambda c: f"n{c[0]}-g{c[1]}-rb{c[5]}")
def test_warp_radix_tile_kernels_on_any_device(case):
    """Warp's CUDA radix path (tile_sort blocks) runs on the CPU device too (one lane per block):
    checked here, where the CPU's default is the one-thread-per-block loops."""
    slug = next((s for s in open_all() if s.startswith("warp:")), None)
    if slug is None:
        pytest.skip("no Warp device")
    from gpgpu.workloads.sort.warp import GridBuilder

    n, grid, data, local_size, items, radix_bits = case
    device = open_all()[slug]
    host = SORT.make_inputs(params(n, grid, data), np.random.default_rng(SEED))["positions"]
    builder = GridBuilder(device, n, grid, "radix", local_size, items, radix_bits, tiles=True)
    order, cell_start = builder.enqueue(device.input_buffer(host, "copy").arg)
    device.synchronize()
    want = SORT.reference({"grid": grid}, {"positions": host})
    assert order.numpy().tolist() == want["order"].tolist()
    assert cell_start.numpy().tolist() == want["cell_start"].tolist()
