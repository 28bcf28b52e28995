"""Every available backend keeps the small interface: availability with a reason, described
devices with a timer and limits, build errors that carry the compiler log and the source path."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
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


# ---- the written contract (gpgpu/backends/contract.py), for every device present ----------------
KERNEL_SLUGS = [s for s in open_all() if s.split(":")[0] in backends.KERNEL_BACKENDS]


@pytest.mark.parametrize("slug", list(open_all()))
def test_every_device_keeps_its_protocol(slug):
    from gpgpu.backends.contract import BaselineDevice, KernelDevice

    device = open_all()[slug]
    assert isinstance(device, BaselineDevice)
    assert isinstance(device, KernelDevice) == (device.info.backend in backends.KERNEL_BACKENDS)


@pytest.mark.parametrize("slug", KERNEL_SLUGS)
def test_host_strategies_place_the_data_or_skip_with_the_devices_reason(slug):
    from gpgpu.backends.contract import HostInput
    from gpgpu.errors import Skip

    device = open_all()[slug]
    host = np.arange(1024, dtype=np.float32) * 0.5
    for strategy, reason in device.info.host_memory.items():
        if reason:
            with pytest.raises(Skip) as skip:
                device.input_buffer(host, strategy)
            assert reason in skip.value.reason and strategy in skip.value.reason
            continue
        placed = device.input_buffer(host, strategy)
        assert isinstance(placed, HostInput)
        placed.upload()
        device.synchronize()
        np.testing.assert_array_equal(device.download(placed.arg, host.shape, np.float32), host, err_msg=strategy)


@pytest.mark.parametrize("slug", KERNEL_SLUGS)
def test_fill_then_download_and_the_timer(slug):
    device = open_all()[slug]
    buffer = device.empty((4096,), np.float32)
    device.fill(buffer, np.nan, 4096)
    elapsed = device.time(lambda: device.fill(buffer, 2.5, 1000))
    got = device.download(buffer, (4096,), np.float32)
    assert np.all(got[:1000] == 2.5) and np.all(np.isnan(got[1000:]))
    assert isinstance(elapsed, float) and 0 < elapsed < 10


@pytest.mark.parametrize("slug", KERNEL_SLUGS)
def test_download_into_a_given_array_fills_that_array(slug):
    """download(out=...) writes the array the caller keeps (a frame's read-back buffer), on every
    path: Warp CUDA copies into it directly (_copy_into, tried here on warp:cpu, where download
    itself takes the general path), everything else through a host copy."""
    device = open_all()[slug]
    buffer = device.empty((4096,), np.float32)
    device.fill(buffer, 1.5, 4096)
    out = np.zeros(4096, np.float32)
    assert device.download(buffer, (4096,), np.float32, out=out) is out and np.all(out == 1.5)
    if slug.startswith("warp:"):
        import warp as wp

        again = np.zeros(4096, np.float32)
        assert device._copy_into(again, buffer) and np.all(again == 1.5)
        device.fill(buffer, -2.0, 4096)
        assert device._copy_into(again, buffer) and np.all(again == -2.0), "the cached view sees the new data"
        vec = wp.zeros(1024, dtype=wp.vec4, device=device.dev)
        assert device._copy_into(np.ones(4096, np.float32), vec)
        assert not device._copy_into(np.zeros(4095, np.float32), vec), "a size mismatch takes the general path"
        assert not device._copy_into(np.zeros(4096, np.float64), buffer)


@pytest.mark.parametrize("slug", KERNEL_SLUGS)
def test_kernel_report_names_the_kernel(slug):
    from gpgpu.workloads.ceiling import defines
    from gpgpu.workloads.spec import Cell

    device = open_all()[slug]
    cell = Cell("ceiling", "copy", slug, (("n", 1024), ("local_size", 32), ("items_per_thread", 4),
                                           ("access", "strided"), ("vector_width", 4)))
    if slug.startswith("warp"):
        kernel = kernelsrc.warp_module("ceiling/ceiling_warp.py").ceiling_copy
        report = device.kernel_report(device.build(kernel, block_dim=32))
    elif slug.startswith("opencl"):
        report = device.kernel_report(device.build("ceiling/ceiling.cl", defines(cell)), "ceiling_copy")
    else:
        report = device.kernel_report(device.build("ceiling/ceiling.comp", {**defines(cell), "KERNEL_COPY": 1}))
    assert report["kernel"]


def test_two_gl_devices_in_one_process_keep_to_their_own_context():
    """Opening a GL context makes it current, and moderngl releases dropped objects in whatever
    context is current: a reduce cell on the first device failed with another's GL error, or
    read another's buffers, once a second device had been opened and a third dropped (CI saw
    this when tests opened devices of their own)."""
    import gc

    from gpgpu.harness.measure import MeasureConfig, measure
    from gpgpu.workloads import get
    from gpgpu.workloads.spec import Cell

    if backends.availability("glsl") is not None:
        pytest.skip(f"glsl unavailable: {backends.availability('glsl')}")
    glsl = backends.module("glsl")
    first, second = glsl.open_devices()[0], glsl.open_devices()[0]
    spec = get("reduce")
    once = MeasureConfig(warmup=0, min_samples=1, max_samples=1, budget_s=0.0, end_to_end_budget_s=0.0)
    try:
        for device in (first, second, first):
            for variant in ("vec4", "private"):
                params = {a: spec.axes[a].default[0] for a in spec.variant_axes(variant)}
                params.update(n=1031, op="sum", local_size=64, items_per_thread=4)
                cell = Cell("reduce", variant, device.info.slug, tuple(params.items()))
                inputs = spec.make_inputs(cell.p, np.random.default_rng(7))
                record = measure(cell, spec, device, inputs, spec.reference(cell.p, inputs), once)
                assert record["status"] == "verified", f"{cell.key()}: {record.get('reason')}"
                gc.collect()
            dropped = glsl.open_devices()[0]
            del dropped
            gc.collect()
    finally:
        first.close()
        second.close()


def test_an_opencl_kernel_built_for_its_group_size_may_launch_at_it():
    """NVIDIA reported CL_KERNEL_WORK_GROUP_SIZE 256 for kernels built with
    reqd_work_group_size(512, 1, 1) and 32 registers: the declared size is the kernel's limit
    then, the reported one is kept beside it; without the attribute the reported one rules."""
    import types

    from gpgpu.backends import opencl

    info = types.SimpleNamespace(WORK_GROUP_SIZE="wg", COMPILE_WORK_GROUP_SIZE="compile",
                                 PREFERRED_WORK_GROUP_SIZE_MULTIPLE="multiple", LOCAL_MEM_SIZE="local",
                                 PRIVATE_MEM_SIZE="private")

    def device_with(values):
        kernel = types.SimpleNamespace(get_work_group_info=lambda param, dev: values[param])
        built = types.SimpleNamespace(kernel=lambda name: kernel, registers={"k": 32})
        fake = types.SimpleNamespace(cl=types.SimpleNamespace(kernel_work_group_info=info), dev=None)
        return opencl.OpenCLDevice.kernel_report(fake, built, "k")

    common = {"wg": 256, "multiple": 32, "local": 0, "private": 0}
    declared = device_with({**common, "compile": [512, 1, 1]})
    assert declared["max_work_group_size"] == 512 and declared["reported_work_group_size"] == 256
    assert device_with({**common, "compile": [0, 0, 0]})["max_work_group_size"] == 256
    assert device_with({**common, "wg": 1024, "compile": [16, 16, 1]})["max_work_group_size"] == 1024
