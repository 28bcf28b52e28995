"""PCI addresses in NVML's one form, whatever the API's: the executor tells two GPUs of one model
apart by them, and telemetry finds a device's NVML handle."""

from __future__ import annotations

import pytest

from gpgpu.backends import pci
from gpgpu.harness.executors.groups import device_groups


@pytest.mark.parametrize("text, want", [
    ("00000000:17:00", "00000000:17:00.0"),  # Warp: no function
    ("0000:17:00.0", "00000000:17:00.0"),  # the CUDA runtime (CuPy): a 4-digit domain
    ("00000001:b3:00.1", "00000001:B3:00.1"),
    ("3b:00.0", "00000000:3B:00.0"),  # lspci's short form
])
def test_every_form_becomes_nvmls(text, want):
    assert pci.canonical(text) == want


@pytest.mark.parametrize("text", [None, "", "gpu0", "17:00:00:00", "0000:17:00.9"])
def test_an_unreadable_address_is_none_not_a_guess(text):
    assert pci.canonical(text) is None


class FakeNvidiaCL:
    pci_bus_id_nv = 0x17
    pci_slot_id_nv = 6  # the PCI device number (what an H100 at 00:06.0 reported, driver 580)
    pci_domain_id_nv = 1


class FakeOldNvidiaCL:  # a driver without CL_DEVICE_PCI_DOMAIN_ID_NV
    pci_bus_id_nv = 0xB3
    pci_slot_id_nv = 0

    @property
    def pci_domain_id_nv(self):
        raise RuntimeError("clGetDeviceInfo failed: INVALID_VALUE")


class FakePoCL:
    @property
    def pci_bus_id_nv(self):
        raise RuntimeError("clGetDeviceInfo failed: INVALID_VALUE")

    pci_slot_id_nv = pci_bus_id_nv


def test_opencl_reads_nvidias_bus_and_slot_ids():
    assert pci.opencl_address(FakeNvidiaCL()) == "00000001:17:06.0"
    assert pci.opencl_address(FakeOldNvidiaCL()) == "00000000:B3:00.0"
    assert pci.opencl_address(FakePoCL()) is None


def test_two_gpus_of_one_model_run_side_by_side_only_when_their_addresses_differ():
    def gpu(slug, address):
        return {"slug": slug, "hardware": "gpu:nvidia-h100", "features": {"pci_bus_id": address}}

    told = [gpu("opencl:nvidia:0", "00000000:17:00.0"), gpu("warp:cuda:0", "00000000:17:00.0"),
            gpu("opencl:nvidia:1", "00000000:B3:00.0"), gpu("warp:cuda:1", "00000000:B3:00.0")]
    assert device_groups(told, "auto") == [["opencl:nvidia:0", "warp:cuda:0"], ["opencl:nvidia:1", "warp:cuda:1"]]
    untold = [*told[:2], gpu("glsl:nvidia", None)]  # GLSL says no address: nothing can be told apart
    assert device_groups(untold, "auto") == [["opencl:nvidia:0", "warp:cuda:0", "glsl:nvidia"]]
