"""The harness shares a float64 reference between consecutive cells whose reference axes agree
(worker.InputCache). A workload whose reference reads an axis it does not declare would hand later
cells a stale answer: cloth's substeps did, and every substeps=1 cell after a substeps=16 one
failed against the 16-substep reference. So: each workload's reference reads only its declared
axes, and the cache gives each substeps its own reference."""

from __future__ import annotations

import numpy as np
import pytest

from gpgpu import workloads
from gpgpu.harness import matrix as matrix_mod
from gpgpu.harness.worker import InputCache
from gpgpu.workloads.spec import Cell


class ReadTracker(dict):
    """A cell's parameters that remember which keys were read."""

    def __init__(self, *args):
        super().__init__(*args)
        self.read: set[str] = set()

    def __getitem__(self, key):
        self.read.add(key)
        return super().__getitem__(key)

    def get(self, key, default=None):
        self.read.add(key)
        return super().get(key, default)


def first_cell(name: str) -> Cell:
    """The workload's first verify-preset cell on any backend (small sizes)."""
    preset = matrix_mod.load(matrix_mod.preset("verify"))
    preset.sweeps = {name: preset.sweeps.get(name, [{}])}
    slugs = ["opencl:x:y", "glsl:x:y", "warp:cpu", "numpy:cpu", "cupy:cuda:0", "jax:cpu"]
    return matrix_mod.expand(preset, slugs, matrix_mod.Selection())[0]


@pytest.mark.parametrize("name", workloads.names())
def test_reference_reads_only_its_declared_axes(name):
    spec = workloads.get(name)
    cell = first_cell(name)
    inputs = spec.make_inputs(dict(cell.p), np.random.default_rng(1))
    params = ReadTracker(cell.p)
    spec.reference(params, inputs)
    undeclared = params.read - set(spec.reference_axes)
    assert not undeclared, f"{name}'s reference reads {sorted(undeclared)}: declare them in reference_axes"


def test_cache_gives_each_substeps_its_own_cloth_reference():
    spec = workloads.get("cloth")
    base = dict(first_cell("cloth").p, dim=5, collider="off")
    cache = InputCache(seed=7)
    frame = Cell("cloth", "stencil", "opencl:x:y", tuple(dict(base, substeps=16).items()))
    one = Cell("cloth", "stencil", "opencl:x:y", tuple(dict(base, substeps=1).items()))
    inputs, after_frame, _ = cache.get(spec, frame)
    same_inputs, after_one, _ = cache.get(spec, one)
    assert same_inputs is inputs  # the inputs are shared ...
    want = spec.reference(dict(one.p), inputs)  # ... the reference is not
    np.testing.assert_array_equal(after_one["x"], want["x"])
    assert not np.array_equal(after_one["x"], after_frame["x"])
