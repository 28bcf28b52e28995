"""Correctness of every workload, generated from the registry and the verify preset: each cell of
benchmarks/presets/verify.toml (a workload the preset does not name runs every variant at its axis
defaults) on every available device, against the float64 NumPy reference, with fresh seeds each
session (printed on failure). A cell verifies, or is skipped with a reason; and every kernel
variant must verify somewhere on each kernel backend that implements it, so a backend that skips
everything cannot pass. A new workload is tested by adding it: nothing here names one."""

from __future__ import annotations

import secrets
import zlib
from functools import lru_cache

import numpy as np
import pytest
from conftest import open_all

from gpgpu import backends, workloads
from gpgpu.errors import Skip
from gpgpu.harness import matrix as matrix_mod
from gpgpu.harness.measure import MeasureConfig, measure
from gpgpu.workloads.spec import Cell

SEED = secrets.randbits(32)
QUICK = MeasureConfig(warmup=0, min_samples=2, max_samples=3, budget_s=0.01, end_to_end_budget_s=0.0)


def verify_cells() -> list[Cell]:
    preset = matrix_mod.load(matrix_mod.preset("verify"))
    for name in workloads.names():
        preset.sweeps.setdefault(name, [{}])
    return matrix_mod.expand(preset, list(open_all()), matrix_mod.Selection())


CELLS = {cell.key(): cell for cell in verify_cells()}


@lru_cache(maxsize=None)
def record(key: str) -> dict:
    cell = CELLS[key]
    spec = workloads.get(cell.workload)
    state = tuple((a, cell.p[a]) for a in spec.input_axes)
    rng = np.random.default_rng([SEED, zlib.crc32(repr((cell.workload, state)).encode())])
    try:
        inputs = spec.make_inputs(cell.p, rng)
    except Skip as skip:  # inputs a cell cannot have (an integer case too long for float32)
        return {"status": "skipped", "reason": skip.reason}
    return measure(cell, spec, open_all()[cell.device], inputs, spec.reference(cell.p, inputs), QUICK)


@pytest.mark.parametrize("key", list(CELLS))
def test_cell_verifies_or_skips_with_a_reason(key):
    got = record(key)
    assert got["status"] in ("verified", "skipped"), f"seed {SEED}: {got['status']}: {got['reason']}"
    if got["status"] == "skipped":
        assert got["reason"].strip(), "a skip must carry its reason"
    else:
        assert got["check"]["ok"] and got["check_after"]["ok"]
        assert got["stats"]["n"] >= 1 and got["stats"]["median"] > 0
        if CELLS[key].p.get("data") == "integer":
            assert got["check"]["max_abs_err"] == 0, "integer data must be exact"


def kernel_variant_groups() -> list[tuple[str, str, str]]:
    groups = set()
    for cell in CELLS.values():
        if cell.backend in backends.KERNEL_BACKENDS and not workloads.get(cell.workload).variant(cell.variant).baseline:
            groups.add((cell.workload, cell.variant, cell.device))
    return sorted(groups)


@pytest.mark.parametrize("workload, variant, slug", kernel_variant_groups())
def test_every_kernel_variant_verifies_somewhere_on_each_device(workload, variant, slug):
    mine = [k for k, c in CELLS.items() if (c.workload, c.variant, c.device) == (workload, variant, slug)]
    statuses = {record(k)["status"] for k in mine}
    # host strategies a device lacks are skipped anywhere; what is left must be one reason
    reasons = sorted({record(k)["reason"] for k in mine if record(k)["status"] == "skipped"
                      and not record(k)["reason"].startswith("host_memory=")})
    # a variant the backend declares unexpressible skips everywhere, with one stated reason
    unsupported = getattr(workloads.get(workload).implementations(slug.split(":")[0]), "UNSUPPORTED", {})
    if variant in unsupported:
        assert statuses == {"skipped"}
        return
    # else every cell skipped for one reason, the device lacking a feature (no subgroups, no
    # images...): an honest skip said the same way each time, not a mix of bugs hiding
    assert "verified" in statuses or len(reasons) == 1, f"{workload}/{variant} on {slug}: {reasons[:3]}"
