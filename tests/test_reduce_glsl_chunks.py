"""GLSL reduce over an input held in several buffers (reduce/glsl.py's CHUNK_BYTES, 512 MiB on the
box): forced down to a few KiB here, every kernel variant and op still meets its float64 check,
each chunk's partials land after the ones before it, and the vec4 tail of the last chunk counts."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import open_all

from gpgpu.harness.measure import MeasureConfig, measure
from gpgpu.workloads import get
from gpgpu.workloads.reduce import glsl as reduce_glsl
from gpgpu.workloads.spec import Cell

REDUCE = get("reduce")
QUICK = MeasureConfig(warmup=0, min_samples=2, max_samples=2, budget_s=0.01, end_to_end_budget_s=0.0)
SHAPES = {
    "atomic": {"local_size": 64},
    "tree-local": {"local_size": 64},
    "coarsened": {"local_size": 64, "items_per_thread": 8, "access": "contiguous", "finish": "two-pass"},
    "subgroup": {"local_size": 64, "items_per_thread": 8},
    "vec4": {"local_size": 64, "items_per_thread": 8, "access": "strided"},
    "private": {"local_size": 32, "items_per_thread": 16, "access": "strided"},
    "compensated": {"local_size": 64, "items_per_thread": 8, "access": "contiguous"},
}
N = 10_003  # chunks of 1024 floats: nine whole ones and 787 with a tail of 3 past its whole vec4s


def glsl_device():
    devices = [d for slug, d in open_all().items() if slug.startswith("glsl:")]
    if not devices:
        pytest.skip("no GLSL device here (GPGPU_TEST_BACKENDS or the glsl extra / EGL)")
    return devices[0]


def test_chunk_spans_cover_the_input_in_whole_vec4s():
    spans = reduce_glsl.chunk_spans(N, 4096)
    assert [count for _, count in spans] == [1024] * 9 + [787]
    assert [start for start, _ in spans] == list(range(0, N, 1024))
    assert reduce_glsl.chunk_spans(100, 2**29) == [(0, 100)]


# compensated is a sum only
CASES = [(v, op) for v in SHAPES for op in ("sum", "dot", "max") if op == "sum" or v != "compensated"]


@pytest.mark.parametrize("variant, op", CASES)
def test_every_variant_verifies_over_chunks(monkeypatch, variant, op):
    device = glsl_device()
    monkeypatch.setattr(reduce_glsl, "CHUNK_BYTES", 4096)
    state = {"n": N, "op": op, "data": "normal", "host_memory": "copy", **SHAPES[variant]}
    names = REDUCE.variant_axes(variant)
    cell = Cell("reduce", variant, device.info.slug,
                tuple((a, state.get(a, REDUCE.axes[a].default[0])) for a in names))
    inputs = REDUCE.make_inputs(cell.p, np.random.default_rng(3))
    record = measure(cell, REDUCE, device, inputs, REDUCE.reference(cell.p, inputs), QUICK)
    if record["status"] == "skipped":  # a variant the device cannot run at all (e.g. no subgroups)
        assert "subgroup" in record["reason"], record["reason"]
        return
    assert record["status"] == "verified", record["reason"]
    assert record["launch_shape"]["chunks"] == 10
