"""reduce sum at a modest size: the best variants per backend (DESIGN.md's CPU measurements:
one contiguous chunk per work-item on a CPU, grid-stride on a GPU), beside numpy.sum."""

from __future__ import annotations

import pytest
from bench_support import default_device, prepare, run_benchmark

N = 2**22  # 16 MiB of float32

CASES = [
    ("opencl", "private", {"local_size": 64, "items_per_thread": 64, "vector_width": 4}),
    ("opencl", "coarsened", {"local_size": 64, "items_per_thread": 64, "finish": "two-pass"}),
    ("glsl", "subgroup", {"local_size": 64, "items_per_thread": 64}),
    ("glsl", "private", {"local_size": 64, "items_per_thread": 64, "vector_width": 4}),
    ("warp", "private", {"local_size": 64, "items_per_thread": 64, "vector_width": 4}),
    ("numpy", "library", {}),
]


@pytest.mark.parametrize("backend, variant, launch", CASES, ids=[f"{b}-{v}" for b, v, _ in CASES])
def test_reduce_sum(benchmark, ceilings, backend, variant, launch):
    device = default_device(backend)
    access = "contiguous" if device.info.kind == "cpu" else "strided"
    params = {"n": N, "op": "sum", "data": "normal", "host_memory": "copy", "access": access, **launch}
    benchmark.group = f"reduce sum n=2^{N.bit_length() - 1}"
    run_benchmark(benchmark, ceilings, prepare("reduce", variant, backend, params))
