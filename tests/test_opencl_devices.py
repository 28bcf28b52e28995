"""Which OpenCL devices the suite opens: one CPU seen through two PoCLs (the pyopencl wheel's and
Debian's) is one device, the newer PoCL's; two GPUs of one model stay two."""

from __future__ import annotations

from types import SimpleNamespace

import pytest

pytest.importorskip("pyopencl")

from gpgpu.backends import opencl  # noqa: E402

CPU, GPU = 2, 4  # CL_DEVICE_TYPE_CPU, CL_DEVICE_TYPE_GPU


def fake_device(name, driver, kind, version="OpenCL 3.0 PoCL HSTR: pthread-x86_64-pc-linux-gnu-znver3", bus=None):
    return SimpleNamespace(name=name, driver_version=driver, type=kind, version=version, global_mem_size=2**34,
                           pci_bus_id_nv=bus)


def fake_platform(name, vendor, devices):
    return SimpleNamespace(name=name, vendor=vendor, get_devices=lambda: devices)


@pytest.fixture
def opened(monkeypatch):
    """open_devices over fake platforms; returns the (platform name, device driver) it opened."""
    def run(platforms):
        fake_cl = SimpleNamespace(get_platforms=lambda: platforms, device_type=SimpleNamespace(CPU=CPU))
        monkeypatch.setattr(opencl, "_cl", lambda: fake_cl)
        monkeypatch.setattr(opencl, "cannot_build", lambda dev: None)
        monkeypatch.setattr(opencl, "OpenCLDevice", lambda platform, dev: (platform.name, dev.driver_version))
        return opencl.open_devices()
    return run


def test_one_cpu_through_two_pocls_is_one_device_the_newer_pocls(opened):
    wheel = fake_platform("Portable Computing Language", "The pocl project",
                          [fake_device("pthread-AMD EPYC", "3.0-rc2", CPU)])
    debian = fake_platform("Portable Computing Language", "The pocl project",
                           [fake_device("pthread-znver3-AMD EPYC", "3.1+debian", CPU)])
    assert opened([wheel, debian]) == [("Portable Computing Language", "3.1+debian")]
    assert opened([debian, wheel]) == [("Portable Computing Language", "3.1+debian")]


def test_two_gpus_of_one_model_stay_two_devices(opened):
    gpus = [fake_device("NVIDIA H100 80GB HBM3", "580.178.04", GPU, version="OpenCL 3.0 CUDA", bus=bus)
            for bus in (0x17, 0x18)]
    assert len(opened([fake_platform("NVIDIA CUDA", "NVIDIA Corporation", gpus)])) == 2


def test_driver_versions_compare_by_their_leading_numbers():
    assert opencl._version("3.1+debian") > opencl._version("3.0-rc2") > opencl._version("")
    assert opencl._version("5.0+debian") == (5, 0)
