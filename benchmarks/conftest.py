"""pytest-benchmark suites over the best variants (benchmarks/test_bench_*.py).

The cells are built from the harness's own workload and backend classes (the same setup, inputs,
reference and check as `gpgpu run`); the timed callable launches and synchronizes, so
pytest-benchmark's wall clock times the kernel, not the enqueue. Each benchmark's `extra_info`
carries the cell, its device (with the fingerprint `gpgpu compare` checks), GB/s and GFLOP/s from
the compulsory traffic, the fraction of the device's ceiling of that traffic kind (measured once
per session through the ceiling workload; `--no-ceiling` leaves it out) and the verification
figures. `gpgpu import out.json` loads a `--benchmark-json` file as a run.

    pytest benchmarks/ --benchmark-json out.json && gpgpu import out.json
"""

from __future__ import annotations

import pytest
from bench_support import Ceilings


def pytest_addoption(parser):
    parser.addoption("--no-ceiling", action="store_true",
                     help="gpgpu: do not measure the per-device ceilings (no fraction of ceiling)")


@pytest.fixture(scope="session")
def ceilings(request) -> Ceilings:
    return Ceilings(not request.config.getoption("--no-ceiling"))
