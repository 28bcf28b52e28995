"""memspace beyond the generated correctness matrix: every variant on every device at small and
odd sizes gives the exact sums; the stride, bank-stride, walk, table and array-size axes each
run; a wrong sum fails the check; skips carry their reasons; the read patterns are what the spec
says (each element of a global walk read once)."""

from __future__ import annotations

import secrets

import numpy as np
import pytest

from gpgpu.harness.measure import MeasureConfig, measure
from gpgpu.workloads import get
from gpgpu.workloads.memspace import geometry
from gpgpu.workloads.spec import Cell

MEMSPACE = get("memspace")
SEED = secrets.randbits(32)
QUICK = MeasureConfig(warmup=0, min_samples=1, max_samples=2, budget_s=0.005, end_to_end_budget_s=0.0)
SIZES = (1, 4099, 100003)  # one read, a prime, and a size that is no whole number of anything


def make_cell(slug: str, variant: str, **given) -> Cell:
    state = {a: given.get(a, MEMSPACE.axes[a].default[0]) for a in MEMSPACE.variant_axes(variant)}
    return Cell("memspace", variant, slug, tuple(state.items()))


def run_cell(devices, slug: str, variant: str, **given) -> dict:
    cell = make_cell(slug, variant, **given)
    inputs = MEMSPACE.make_inputs(cell.p, np.random.default_rng([SEED, cell.p["n"]]))
    return measure(cell, MEMSPACE, devices[slug], inputs, MEMSPACE.reference(cell.p, inputs), QUICK)


def memspace_devices(devices) -> list[str]:
    return [s for s in devices if MEMSPACE.backend_variants(s.split(":")[0])]


def assert_exact(record: dict, what: str) -> None:
    assert record["status"] == "verified", f"seed {SEED} {what}: {record['status']}: {record['reason']}"
    assert record["check"]["max_abs_err"] == 0 and record["check_after"]["max_abs_err"] == 0, what


@pytest.mark.parametrize("n", SIZES)
def test_every_variant_gives_the_exact_sums_on_every_device(devices, n):
    shape = {"items_per_thread": 5, "local_size": 32, "group": "8x8"}  # odd reads, partial groups
    for slug in memspace_devices(devices):
        for variant in MEMSPACE.backend_variants(slug.split(":")[0]):
            assert_exact(run_cell(devices, slug, variant, n=n, **shape), f"{variant} {slug} n={n}")


@pytest.mark.parametrize("walk", ["interleaved", "contiguous"])
def test_strided_and_random_walks_on_both_walk_orders(devices, walk):
    for slug in memspace_devices(devices):
        if slug.startswith("numpy"):
            continue
        for stride in (1, 2, 7, 32, 64):
            record = run_cell(devices, slug, "global-strided", n=4099, stride=stride, walk=walk, items_per_thread=7)
            assert_exact(record, f"global-strided stride={stride} {walk} {slug}")
        assert_exact(run_cell(devices, slug, "global-random", n=4099, walk=walk), f"global-random {slug}")
        for width in (1, 4, 8, 16):  # vector loads; a width the API lacks is a skip naming it
            record = run_cell(devices, slug, "global-coalesced", n=4099, walk=walk, vector_width=width)
            if record["status"] == "skipped":
                assert f"vector_width={width}" in record["reason"] and width > 4, record["reason"]
            else:
                assert_exact(record, f"global-coalesced vector_width={width} {walk} {slug}")


def test_bank_strides_tables_and_private_arrays(devices):
    for slug in memspace_devices(devices):
        if slug.startswith("numpy"):
            continue
        for bank_stride in (1, 2, 31, 32, 64):
            record = run_cell(devices, slug, "local-banks", n=20000, bank_stride=bank_stride, items_per_thread=40,
                              local_size=64)
            assert_exact(record, f"local-banks bank_stride={bank_stride} {slug}")
        for variant in ("table-broadcast", "table-divergent"):
            for table in ("constant", "global"):
                # 300 reads a work-item: past the 256-float table, so the walk wraps
                assert_exact(run_cell(devices, slug, variant, n=20000, table=table, items_per_thread=300),
                             f"{variant} table={table} {slug}")
        for size in (1, 5, 256):
            assert_exact(run_cell(devices, slug, "private-array", n=20000, array_size=size, items_per_thread=37),
                         f"private-array array_size={size} {slug}")


def test_a_wrong_sum_fails_and_the_right_ones_pass():
    cell = make_cell("opencl:test", "global-strided", n=1000, stride=3, items_per_thread=4, local_size=8)
    inputs = MEMSPACE.make_inputs(cell.p, np.random.default_rng(SEED))
    right = geometry.expected_sums(cell, inputs).astype(np.float32)
    assert MEMSPACE.check(cell, inputs, {}, {"sums": right}).ok
    wrong = right.copy()
    wrong[17] += 1
    got = MEMSPACE.check(cell, inputs, {}, {"sums": wrong})
    assert not got.ok and got.max_abs_err == 1 and "1 of" in got.detail
    other = make_cell("opencl:test", "global-strided", n=1000, stride=5, items_per_thread=4, local_size=8)
    assert not MEMSPACE.check(other, inputs, {}, {"sums": right}).ok, "another stride's sums must not pass"
    nan = right.copy()
    nan[0] = np.nan  # an unwritten (poisoned) sum
    assert not MEMSPACE.check(cell, inputs, {}, {"sums": nan}).ok
    assert not MEMSPACE.check(cell, inputs, {}, {"sums": right[:-1]}).ok


@pytest.mark.parametrize("variant", geometry.WALK_VARIANTS)
@pytest.mark.parametrize("stride", [1, 3, 64])
def test_a_global_walk_reads_every_element_once(variant, stride):
    n = 1001
    cell = make_cell("opencl:test", variant, n=n, stride=stride, items_per_thread=3, local_size=4)
    values = np.arange(1, n + 1, dtype=np.float32)  # distinct: the read values name the elements
    inputs = {"x": values, "perm": np.random.default_rng(SEED).permutation(n).astype(np.uint32)}
    read = geometry._position_values(cell, inputs)
    assert sorted(read[read > 0].tolist()) == values.tolist()
    if variant == "global-strided" and stride > 1:  # neighbouring positions are `stride` elements apart
        assert read[1] - read[0] == stride
    assert geometry.expected_sums(cell, inputs).sum() == values.sum(dtype=np.float64)


def test_skips_carry_their_reason(devices):
    """What a device cannot run is a skip naming why: llvmpipe's loop limit, a work-group past
    the device's limit."""
    for slug in memspace_devices(devices):
        if slug.startswith("glsl"):
            record = run_cell(devices, slug, "global-coalesced", n=2**17, items_per_thread=65536)
            assert record["status"] == "skipped" and "loop" in record["reason"], record["reason"]
        if slug.startswith("opencl") or slug.startswith("glsl"):
            limit = devices[slug].info.max_work_group_size
            if limit < 1024:
                record = run_cell(devices, slug, "local-banks", n=4096, local_size=1024)
                assert record["status"] == "skipped" and "local_size=1024" in record["reason"]
            record = run_cell(devices, slug, "buffer-2d", n=4096, group="32x32")
            assert record["status"] in ("verified", "skipped")
            assert record["status"] == "verified" or record["reason"].strip()


def test_private_array_stores_its_build_report(devices):
    for slug in [s for s in devices if s.startswith("opencl")]:
        record = run_cell(devices, slug, "private-array", n=4096, array_size=256)
        assert record["status"] == "verified", record["reason"]
        report = record["launch_shape"]["build_report"]
        assert report["private_mem_bytes"] >= 0 and isinstance(report["log_lines"], list)
        assert report["log_source"]


def test_on_chip_variants_are_judged_at_their_working_set():
    for variant, want in (("local-banks", 4 * geometry.TILE), ("table-divergent", 4 * geometry.TABLE_SIZE)):
        cell = make_cell("opencl:test", variant)
        assert geometry.launch_shape(cell)["working_set_bytes"] == want
    random = make_cell("opencl:test", "global-random", n=1000)
    assert MEMSPACE.traffic(random).bytes_read == 8 * 1000  # the data and its index
