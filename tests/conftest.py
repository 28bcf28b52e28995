"""Device fixtures: every available backend device, opened once per test session in-process.

GPGPU_TEST_BACKENDS=opencl,glsl narrows the set (a comma list of backends)."""

from __future__ import annotations

import os

import pytest

from gpgpu import backends

_DEVICES: dict[str, object] | None = None


def selected_backends() -> list[str]:
    wanted = os.environ.get("GPGPU_TEST_BACKENDS")
    names = [b.strip() for b in wanted.split(",")] if wanted else list(backends.BACKENDS)
    return [b for b in names if b in backends.BACKENDS]


def open_all() -> dict[str, object]:
    """slug -> Device for every backend that is available here."""
    global _DEVICES
    if _DEVICES is None:
        _DEVICES = {}
        for name in selected_backends():
            if backends.availability(name) is None:
                for device in backends.module(name).open_devices():
                    _DEVICES[device.info.slug] = device
    return _DEVICES


def first_kernel_backend() -> str:
    """The first of opencl, glsl, warp available here, for tests of the harness that need some
    kernel backend but not a particular one (PoCL can be unable to build on a new CPU)."""
    for name in backends.KERNEL_BACKENDS:
        if backends.availability(name) is None:
            return name
    pytest.skip("no kernel backend is available here")


def kernel_device_slugs() -> list[str]:
    return [s for s in open_all() if s.split(":")[0] in backends.KERNEL_BACKENDS]


@pytest.fixture(scope="session")
def devices() -> dict[str, object]:
    return open_all()


def pytest_report_header(config):
    lines = []
    for name in backends.BACKENDS:
        reason = backends.availability(name)
        lines.append(f"gpgpu backend {name}: {'available' if reason is None else reason}")
    return lines
