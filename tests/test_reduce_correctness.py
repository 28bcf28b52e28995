"""reduce beyond the generated correctness matrix (tests/test_correctness.py): every kernel
variant verifies somewhere, host-memory strategies verify or skip with a reason, the two-pass
tree is deterministic, and the compensated sum earns its tight bound on cancelling data."""

from __future__ import annotations

import secrets

import numpy as np
import pytest

from gpgpu.harness.measure import MeasureConfig, measure
from gpgpu.workloads import get
from gpgpu.workloads.spec import Cell

REDUCE = get("reduce")
SEED = secrets.randbits(32)
QUICK = MeasureConfig(warmup=0, min_samples=2, max_samples=3, budget_s=0.01, end_to_end_budget_s=0.0)

# Launch shapes: a non-power-of-two work-group, and both access patterns and finishes.
SHAPES = {
    "atomic": [{"local_size": 64}],
    "tree-local": [{"local_size": 64}, {"local_size": 96}],
    "coarsened": [{"local_size": 64, "items_per_thread": 8, "access": a, "finish": f}
                  for a in ("strided", "contiguous") for f in ("two-pass", "atomic")],
    "subgroup": [{"local_size": 64, "items_per_thread": 8}],
    "vec4": [{"local_size": 64, "items_per_thread": 8, "access": a} for a in ("strided", "contiguous")],
    "private": [{"local_size": 32, "items_per_thread": 16, "access": a, "vector_width": w}
                for a in ("strided", "contiguous") for w in (4, 16)],
    "compensated": [{"local_size": 64, "items_per_thread": 8, "access": a} for a in ("strided", "contiguous")],
    "library": [{}],
}


def run_cell(devices, slug, variant, params, host_memory="copy"):
    full = {"host_memory": host_memory, **params}
    names = REDUCE.variant_axes(variant)
    defaults = {a: REDUCE.axes[a].default[0] for a in names}
    state = {a: full.get(a, defaults[a]) for a in names}
    cell = Cell("reduce", variant, slug, tuple(state.items()))
    inputs = REDUCE.make_inputs(cell.p, np.random.default_rng(SEED))
    ref = REDUCE.reference(cell.p, inputs)
    return measure(cell, REDUCE, devices[slug], inputs, ref, QUICK)


def test_every_kernel_variant_verifies_somewhere_per_kernel_backend(devices):
    """A backend that skips every variant would pass the test above while proving nothing."""
    for slug in [s for s in devices if s.split(":")[0] in ("opencl", "glsl", "warp")]:
        verified = [v for v in REDUCE.backend_variants(slug.split(":")[0])
                    if run_cell(devices, slug, v, {"n": 2**12, "op": "sum", "data": "normal",
                                                   **SHAPES[v][0]})["status"] == "verified"]
        assert len(verified) >= 3, f"{slug}: only {verified} verify"


@pytest.mark.parametrize("strategy", ["copy", "pinned", "mapped", "zero-copy", "svm"])
def test_host_memory_strategies_verify_or_skip_with_reason(devices, strategy):
    for slug in devices:
        backend = slug.split(":")[0]
        variant = "coarsened" if "coarsened" in REDUCE.backend_variants(backend) else "library"
        if variant not in REDUCE.backend_variants(backend):
            continue
        record = run_cell(devices, slug, variant, {"n": 2**14, "op": "sum", "data": "normal", **SHAPES[variant][0]},
                          host_memory=strategy)
        assert record["status"] in ("verified", "skipped"), f"{slug} {strategy}: {record['reason']}"
        if record["status"] == "skipped":
            assert strategy in record["reason"]
        elif record.get("end_to_end"):
            assert record["end_to_end"]["stats"]["median"] > 0


def test_two_pass_tree_is_deterministic(devices):
    for slug in devices:
        if "tree-local" not in REDUCE.backend_variants(slug.split(":")[0]):
            continue
        c = Cell("reduce", "tree-local", slug, (("n", 2**14), ("op", "sum"), ("data", "normal"),
                                                ("host_memory", "copy"), ("local_size", 256)))
        inputs = REDUCE.make_inputs(c.p, np.random.default_rng(SEED))
        launch = REDUCE.setup_for("tree-local", c.backend)(c, devices[slug], inputs)
        values = []
        for _ in range(2):
            launch.run()
            devices[slug].synchronize()
            values.append(launch.outputs()["result"].tobytes())
        assert values[0] == values[1], slug


@pytest.mark.parametrize("access", ["strided", "contiguous"])
def test_compensated_sum_is_accurate_where_plain_float32_is_not(devices, access):
    """On cancelling data (pairs +-1e8 among values in [0, 1)) the plain sum's error is of the order
    of the result itself, and only its loose sum|x| bound lets it pass; the compensated sum must
    meet a bound hundreds of times tighter, and does, with an error far below the plain one's."""
    n = 2**16
    for slug in [s for s in devices if "compensated" in REDUCE.backend_variants(s.split(":")[0])]:
        shape = {"local_size": 64, "items_per_thread": 8, "access": access}
        plain = run_cell(devices, slug, "coarsened", {"n": n, "op": "sum", "data": "cancelling", **shape})
        kahan = run_cell(devices, slug, "compensated", {"n": n, "op": "sum", "data": "cancelling", **shape})
        assert plain["status"] == kahan["status"] == "verified", (slug, plain["reason"], kahan["reason"])
        assert kahan["check"]["tolerance"] * 100 < plain["check"]["tolerance"], slug
        assert kahan["check"]["max_abs_err"] * 1000 < plain["check"]["max_abs_err"], slug
