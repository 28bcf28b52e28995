"""Every available backend keeps the small interface: availability with a reason, described
devices with a timer and limits, build errors that carry the compiler log and the source path."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest
from conftest import open_all, selected_backends

from gpgpu import backends
from gpgpu.backends import kernelsrc
from gpgpu.errors import KernelBuildError

HERE = Path(__file__).resolve().parent


@pytest.mark.parametrize("name", backends.BACKENDS)
def test_availability_is_none_or_a_reason(name):
    reason = backends.availability(name)
    assert reason is None or (isinstance(reason, str) and reason.strip())


def test_embedded_default_devices_are_available():
    """On the CPU machine the three languages each have a device (PoCL, llvmpipe, warp:cpu)."""
    slugs = list(open_all())
    for backend in [b for b in ("opencl", "glsl", "warp", "numpy") if b in selected_backends()]:
        if backends.availability(backend) is None:
            assert any(s.startswith(backend + ":") for s in slugs), backend


@pytest.mark.parametrize("slug", list(open_all()))
def test_device_description(slug):
    info = open_all()[slug].info
    assert info.slug == slug and slug.startswith(info.backend + ":")
    assert info.kind in ("cpu", "gpu") and info.name and info.timer
    assert info.fingerprint() == info.fingerprint() and len(info.fingerprint()) == 16
    assert set(info.host_memory) == {"copy", "pinned", "mapped", "zero-copy", "svm"}
    assert info.host_memory["copy"] is None
    assert all(reason is None or reason.strip() for reason in info.host_memory.values())
    if info.backend in backends.KERNEL_BACKENDS:
        assert info.max_work_group_size and info.max_work_group_size >= 1


@pytest.fixture
def test_kernels():
    kernelsrc.set_root(HERE / "kernels")
    yield
    kernelsrc.set_root(None)


@pytest.mark.parametrize("slug", [s for s in open_all() if s.split(":")[0] in ("opencl", "glsl")])
def test_build_error_carries_log_options_and_path(slug, test_kernels):
    device = open_all()[slug]
    source = "broken/broken.cl" if slug.startswith("opencl") else "broken/broken.comp"
    with pytest.raises(KernelBuildError) as err:
        device.build(source, {"SOME_DEFINE": 3})
    assert err.value.source_path.endswith(source)
    assert "SOME_DEFINE" in err.value.options
    assert err.value.log and "error" in err.value.log.lower()
    assert str(err.value).startswith("kernel build failed: ") and "\n" not in str(err.value)


@pytest.mark.parametrize("slug", [s for s in open_all() if s.startswith("warp:")])
def test_warp_build_error_carries_log_and_path(slug):
    spec = importlib.util.spec_from_file_location("broken_warp", HERE / "kernels" / "broken" / "broken_warp.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    with pytest.raises(KernelBuildError) as err:
        open_all()[slug].build(module.broken)
    assert "broken_warp.py" in err.value.source_path
    assert "undefined_name" in err.value.log


@pytest.mark.parametrize("slug", [s for s in open_all() if s.split(":")[0] in ("opencl", "glsl")])
def test_builds_are_cached(slug):
    device = open_all()[slug]
    source = "ceiling/ceiling.cl" if slug.startswith("opencl") else "ceiling/ceiling.comp"
    from gpgpu.workloads.ceiling import defines
    from gpgpu.workloads.spec import Cell

    cell = Cell("ceiling", "read", slug, (("n", 1024), ("local_size", 32), ("items_per_thread", 4),
                                           ("access", "strided")))
    extra = {"KERNEL_READ": 1} if slug.startswith("glsl") else {}
    first = device.build(source, {**defines(cell), **extra})
    assert device.build(source, {**defines(cell), **extra}) is first
