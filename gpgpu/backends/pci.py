"""A GPU's PCI address in one form, whichever API reports it: NVML's `DDDDDDDD:BB:SS.F` (domain,
bus, slot, function in hex), the form nvmlDeviceGetHandleByPciBusId takes. With it the executor
tells two GPUs of one model apart (they run side by side) and telemetry finds a device's NVML
handle on a multi-GPU host. The APIs report it three ways:

- OpenCL on NVIDIA: cl_nv_device_attribute_query's bus and slot ids, the slot id being the PCI
  device number (function 0: the H100 at 00000000:00:06.0 reports bus 0, slot 6 with driver 580;
  reading it as device << 3 | function gave 00:00.6, which NVML does not know), and
  the domain where the driver has CL_DEVICE_PCI_DOMAIN_ID_NV (pyopencl reads no cl_khr_pci_bus_info,
  so other vendors' OpenCL devices report none);
- Warp: Device.pci_bus_id, `DDDDDDDD:BB:SS` (no function: CUDA devices are function 0);
- CuPy: Device.pci_bus_id, the CUDA runtime's `DDDD:BB:SS.F`.

GLSL and jax say nothing that maps to a PCI address (EGL names a CUDA ordinal at best), so their
GPU devices keep the model-wide hardware key and run one after another."""

from __future__ import annotations

import re
from typing import Any

_ADDRESS = re.compile(r"^(?:([0-9a-fA-F]{1,8}):)?([0-9a-fA-F]{1,2}):([0-9a-fA-F]{1,2})(?:\.([0-7]))?$")


def canonical(text: str | None) -> str | None:
    """`DDDDDDDD:BB:SS.F` from any of the forms above (None for None or an unreadable text)."""
    if not text:
        return None
    match = _ADDRESS.match(text.strip())
    if not match:
        return None
    domain, bus, slot, function = match.groups()
    return from_parts(int(domain or "0", 16), int(bus, 16), int(slot, 16), int(function or "0"))


def from_parts(domain: int, bus: int, slot: int, function: int = 0) -> str:
    return f"{domain:08X}:{bus:02X}:{slot:02X}.{function}"


def opencl_address(dev: Any) -> str | None:
    """The address an OpenCL device reports (None where it reports none, e.g. PoCL's CPU)."""
    bus, slot = _read(lambda: dev.pci_bus_id_nv), _read(lambda: dev.pci_slot_id_nv)
    if bus is None or slot is None:
        return None
    domain = _read(lambda: dev.pci_domain_id_nv) or 0
    return from_parts(domain, bus, slot)


def _read(get):
    try:
        return get()
    except Exception:  # the attribute or the extension is missing: the device reports nothing
        return None
