"""reduce's local_extra axis (the occupancy experiment's local-memory axis): tree-local reserves that
many bytes of local/shared memory per work-group beyond its scratch. The cells verify, the pad is
really allocated (the drivers count it), the theoretical occupancy falls with it on a device model
that limits by shared memory, a total over the device's limit is a skip with the sizes, warp:cpu
is a planned skip, and the axis makes no cells for the variants that do not take it."""

from __future__ import annotations

import secrets

import numpy as np
import pytest

from gpgpu.backends import occupancy
from gpgpu.backends.base import DeviceInfo
from gpgpu.errors import KernelBuildError, Skip
from gpgpu.harness import plan as plan_mod
from gpgpu.harness.matrix import Matrix, Selection, expand
from gpgpu.harness.measure import MeasureConfig, measure
from gpgpu.workloads import get
from gpgpu.workloads.reduce import WARP_CPU_NO_SHARED, require_local_memory
from gpgpu.workloads.reduce.geometry import defines, plan
from gpgpu.workloads.spec import Cell

REDUCE = get("reduce")
SEED = secrets.randbits(32)
QUICK = MeasureConfig(warmup=0, min_samples=2, max_samples=3, budget_s=0.01, end_to_end_budget_s=0.0)
KERNEL_BACKENDS = ("opencl", "glsl", "warp")
EXTRAS = (0, 4096, 16384)  # 16384 + the scratch fits llvmpipe's 32 KiB


def tree_cell(slug: str, local_extra: int, local_size: int = 64, n: int = 2**14 + 3, op: str = "sum") -> Cell:
    state = {"n": n, "op": op, "data": "normal", "host_memory": "copy", "local_size": local_size,
             "local_extra": local_extra}
    assert set(state) == set(REDUCE.variant_axes("tree-local"))
    return Cell("reduce", "tree-local", slug, tuple(state.items()))


def run(devices, cell: Cell) -> dict:
    inputs = REDUCE.make_inputs(cell.p, np.random.default_rng(SEED))
    return measure(cell, REDUCE, devices[cell.device], inputs, REDUCE.reference(cell.p, inputs), QUICK)


def kernel_slugs(devices) -> list[str]:
    return [s for s in devices if s.split(":")[0] in KERNEL_BACKENDS]


def h100() -> DeviceInfo:
    return DeviceInfo(slug="opencl:nvidia:h100", backend="opencl", name="NVIDIA H100 80GB HBM3", vendor="NVIDIA",
                      kind="gpu", local_mem_bytes=48 * 1024, features={"compute_capability": "9.0"})


@pytest.mark.parametrize("op", ["sum", "max"])
def test_cells_verify_at_several_local_extra_values(devices, op):
    """On every kernel backend (warp:cpu too, by calling its setup past the planned skip: the kernel
    with its pad tile must still compute), and the local bytes the cell reports grow by the pad."""
    slugs = kernel_slugs(devices)
    if not slugs:
        pytest.skip("no kernel backend here")
    for slug in slugs:
        shared = {}
        for extra in EXTRAS:
            record = run(devices, tree_cell(slug, extra, op=op))
            assert record["status"] == "verified", f"{slug} local_extra={extra}: {record.get('reason')}"
            shared[extra] = record["occupancy"]["shared_bytes"]
        for extra in EXTRAS:
            assert shared[extra] == shared[0] + extra, f"{slug}: {shared}"


def test_opencl_driver_counts_the_pad(devices):
    """CL_KERNEL_LOCAL_MEM_SIZE is the compiler's figure, not ours: an array nothing reads would be
    deleted (PoCL reports only the scratch then), so this checks the keep-alive trick works."""
    slugs = [s for s in devices if s.startswith("opencl:")]
    if not slugs:
        pytest.skip("no OpenCL device here")
    for slug in slugs:
        device = devices[slug]
        for extra in (0, 8192):
            cell = tree_cell(slug, extra, local_size=128)
            pl = plan(cell)
            options = {**defines(cell, pl), **({"LOCAL_EXTRA_WORDS": extra // 4} if extra else {})}
            report = device.kernel_report(device.build("reduce/reduce.cl", options), "reduce_tree")
            assert report["local_mem_bytes"] >= 4 * 128 + extra, (slug, extra, report)


def test_glsl_driver_counts_the_pad(devices):
    """GLSL shared sizes are ours to declare, so check the driver's own count instead: a pad that
    takes the total one word past GL_MAX_COMPUTE_SHARED_MEMORY_SIZE fails to link (Mesa removes an
    unused shared array before it checks, and such a shader would link), one that fills it exactly
    links."""
    slugs = [s for s in devices if s.startswith("glsl:")]
    if not slugs:
        pytest.skip("no GLSL device here")
    for slug in slugs:
        device = devices[slug]
        limit, ls = device.info.local_mem_bytes, 128
        if not limit:
            continue
        cell = tree_cell(slug, 0, local_size=ls)
        base = {**defines(cell, plan(cell)), "KERNEL_TREE": 1, "FLOAT_ATOMIC_ADD": 0}
        fits = (limit - 4 * ls) // 4
        device.build("reduce/reduce.comp", {**base, "LOCAL_EXTRA_WORDS": fits}, limit)
        with pytest.raises(KernelBuildError):
            device.build("reduce/reduce.comp", {**base, "LOCAL_EXTRA_WORDS": fits + 1}, limit + 4)


def test_warp_tile_kernel_reserves_the_pad():
    """Warp sizes a tile kernel's shared memory in codegen from every shared tile it declares, and
    keeps the figure in the module's metadata (`<kernel>_forward_smem_bytes`, what each CUDA launch
    requests as dynamic shared memory; loaded from the kernel cache too): the pad adds its bytes."""
    wp = pytest.importorskip("warp")
    from gpgpu.backends import kernelsrc

    wp.config.quiet = True
    kernels = kernelsrc.warp_module("reduce/reduce_warp.py")
    sizes = {}
    for words in (0, 1024, 4096):
        kernel = kernels.tree_kernel("sum", 128, words)
        wp.load_module(kernel.module, device="cpu", block_dim=1)
        meta = kernel.module.execs[(None, 1)].meta
        sizes[words] = sum(v for k, v in meta.items() if k.endswith("_forward_smem_bytes"))
    assert sizes[0] > 0
    assert sizes[1024] == sizes[0] + 4096 and sizes[4096] == sizes[0] + 16384, sizes


@pytest.mark.parametrize("local_size", [64, 128, 256])
def test_theoretical_occupancy_falls_as_local_extra_grows(local_size):
    """The CPUs here have no occupancy model: on sm_90 (228 KiB an SM, 1 KiB reserved a block) the
    bytes a tree-local cell passes to occupancy.describe (scratch + pad) lower the resident blocks."""
    info = h100()
    extras = [0, 4096, 8192, 16384, 32768]
    figures = []
    for extra in extras:
        need = require_local_memory(tree_cell(info.slug, extra, local_size), 4 * local_size, 228 * 1024, "SM")
        assert need == 4 * local_size + extra
        figures.append(occupancy.describe(info, local_size, None, need))
    occ = [f["theoretical_occupancy"] for f in figures]
    assert occ == sorted(occ, reverse=True), occ
    assert occ[-1] < occ[0], occ
    assert figures[-1]["limited_by"] == "shared"
    # 32 KiB + scratch + 1 KiB reserved: six blocks fit 228 KiB
    assert figures[-1]["blocks_per_sm"] == 228 * 1024 // (4 * local_size + 32768 + 1024)


def test_over_the_device_limit_is_a_skip_with_the_sizes(devices):
    for slug in kernel_slugs(devices):
        info = devices[slug].info
        limit = info.local_mem_bytes if slug != "warp:cpu" else 256 * 1024
        if not limit or limit + 4 > REDUCE.axes["local_extra"].maximum:
            continue
        record = run(devices, tree_cell(slug, limit))  # the pad alone fills the device: with the scratch, over
        assert record["status"] == "skipped", (slug, record.get("reason"))
        assert f"local_extra={limit} needs" in record["reason"], record["reason"]
        assert record["reason"].endswith(f" is {limit}"), record["reason"]
    want = r"local_extra=32768 needs 33024 bytes .*\+ 32768 extra\); GL_MAX_COMPUTE_SHARED_MEMORY_SIZE is 32768"
    with pytest.raises(Skip, match=want):
        require_local_memory(tree_cell("glsl:x", 32768), 256, 32768, "GL_MAX_COMPUTE_SHARED_MEMORY_SIZE")


def _plan(devices_info: list[DeviceInfo], sweep: dict) -> plan_mod.Plan:
    matrix = Matrix("test", sweeps={"reduce": [sweep]})
    return plan_mod.build(matrix, Selection(), [i.as_dict() for i in devices_info], with_ceilings=False)


def warp_cpu_info() -> DeviceInfo:
    return DeviceInfo(slug="warp:cpu", backend="warp", name="cpu", vendor="", kind="cpu", max_work_group_size=1,
                      ignored_axes={"local_size": "one thread"})


def test_warp_cpu_pad_is_a_planned_skip():
    planned = _plan([warp_cpu_info()], {"variants": ["tree-local"], "n": [2**14], "op": ["sum"],
                                        "local_size": [64], "local_extra": [0, 4096, 8192]})
    cells = planned.cells["warp:cpu"]
    keys = {c.p["local_extra"]: c.key() for c in cells}
    assert set(keys) == {0, 4096, 8192}
    assert keys[0] not in planned.skips
    assert planned.skips[keys[4096]] == planned.skips[keys[8192]] == WARP_CPU_NO_SHARED


def test_a_partial_word_is_a_planned_skip():
    planned = _plan([h100()], {"variants": ["tree-local"], "n": [2**14], "local_extra": [4096, 4098]})
    reasons = {c.p["local_extra"]: planned.skips.get(c.key()) for c in planned.cells["opencl:nvidia:h100"]}
    assert reasons[4096] is None
    assert reasons[4098] == "local_extra=4098 is not a whole number of 4-byte words"


def test_other_variants_make_no_cells_of_local_extra():
    """A sweep naming local_extra for variants without it adds no duplicates of theirs."""
    slugs = ["opencl:nvidia:h100"]
    base = {"variants": ["tree-local", "coarsened", "vec4"], "n": [2**14], "local_size": [64, 256]}
    plain = expand(Matrix("t", sweeps={"reduce": [base]}), slugs, Selection())
    padded = expand(Matrix("t", sweeps={"reduce": [{**base, "local_extra": [0, 4096, 8192]}]}), slugs, Selection())

    def by_variant(cells):
        out = {}
        for c in cells:
            out.setdefault(c.variant, []).append(c.key())
        return out

    plain, padded = by_variant(plain), by_variant(padded)
    for variant in ("coarsened", "vec4"):
        assert padded[variant] == plain[variant]
        assert all("local_extra" not in key for key in padded[variant])
    assert len(padded["tree-local"]) == 3 * len(plain["tree-local"]) == 6
    assert len(set(padded["tree-local"])) == 6
