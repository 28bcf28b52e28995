"""blur at a modest size: the separable variants (tile in local memory, intermediate in global
memory) per backend, beside NumPy's float32 passes."""

from __future__ import annotations

import pytest
from bench_support import prepare, run_benchmark

SIZE, RADIUS = 2**10, 8

CASES = [(backend, variant) for backend in ("opencl", "glsl", "warp")
         for variant in ("separable-local", "separable-global")] + [("numpy", "library")]


@pytest.mark.parametrize("backend, variant", CASES, ids=[f"{b}-{v}" for b, v in CASES])
def test_blur(benchmark, ceilings, backend, variant):
    params = {"size": SIZE, "radius": RADIUS, "data": "normal", "host_memory": "copy", "group": "16x16",
              "weights": "constant"}
    benchmark.group = f"blur size=2^{SIZE.bit_length() - 1} radius={RADIUS}"
    run_benchmark(benchmark, ceilings, prepare("blur", variant, backend, params))
