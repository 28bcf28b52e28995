"""The ceiling kernels verify on every kernel-backend device (at a small size here; the run uses
the fixed working set of ceiling.cells_for)."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import kernel_device_slugs, open_all

from gpgpu.backends.base import DeviceInfo
from gpgpu.harness.measure import MeasureConfig, measure
from gpgpu.workloads import ceiling, get
from gpgpu.workloads.spec import Cell

CEILING = get("ceiling")
QUICK = MeasureConfig(warmup=0, min_samples=2, max_samples=3, budget_s=0.01)


def small(cell: Cell) -> Cell:
    params = dict(cell.params)
    params["n"] = min(params["n"], 2**20) if cell.variant != "fma" else 1000
    return Cell(cell.workload, cell.variant, cell.device, tuple(params.items()))


@pytest.mark.parametrize("slug", kernel_device_slugs())
def test_every_ceiling_shape_verifies_or_skips_with_reason(slug):
    device = open_all()[slug]
    cells = [small(c) for c in ceiling.cells_for(device.info)]
    assert {c.variant for c in cells} == {"read", "copy", "fma"}
    statuses = []
    for cell in cells:
        inputs = CEILING.make_inputs(cell.p, np.random.default_rng(11))
        record = measure(cell, CEILING, device, inputs, CEILING.reference(cell.p, inputs), QUICK)
        assert record["status"] in ("verified", "skipped"), f"{cell.key()}: {record['reason']}"
        if record["status"] == "skipped":
            assert record["reason"]
        statuses.append((cell.variant, record["status"]))
    for kind in ("read", "copy", "fma"):
        assert (kind, "verified") in statuses, f"{slug}: no {kind} ceiling verified"


def test_working_set_is_at_least_four_times_the_last_level_cache():
    info = DeviceInfo(slug="x:y", backend="x", name="d", vendor="v", kind="cpu",
                      llc_bytes=100 * 2**20, max_alloc_bytes=2**34)
    size, why = ceiling.working_set_bytes(info)
    assert size >= 4 * info.llc_bytes and "4x" in why
    capped = DeviceInfo(slug="x:y", backend="x", name="d", vendor="v", kind="cpu",
                        llc_bytes=100 * 2**20, max_alloc_bytes=128 * 2**20)
    size, why = ceiling.working_set_bytes(capped)
    assert size == 128 * 2**20 and "capped by max allocation" in why


def test_a_wrong_copy_fails_the_ceiling_check():
    cell = Cell("ceiling", "copy", "x:y", (("n", 1024), ("local_size", 64), ("items_per_thread", 4),
                                             ("access", "strided"), ("vector_width", 4)))
    inputs = CEILING.make_inputs(cell.p, np.random.default_rng(0))
    ref = CEILING.reference(cell.p, inputs)
    good = CEILING.check(cell, inputs, ref, {"result": inputs["x"].copy()})
    wrong = inputs["x"].copy()
    wrong[17] += 1
    assert good.ok and not CEILING.check(cell, inputs, ref, {"result": wrong}).ok
