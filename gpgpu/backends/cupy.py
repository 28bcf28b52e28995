"""CuPy as a peer baseline where it is installed (CUB reductions, cupyx filters): CUDA events."""

from __future__ import annotations

from gpgpu.backends import pci
from gpgpu.backends.base import Device, DeviceInfo
from gpgpu.backends.host import BASELINE_ONLY
from gpgpu.errors import missing_package

TIMER = "cuda-event"


def availability() -> str | None:
    try:
        import cupy
    except ImportError:
        return missing_package("cupy", " (a peer baseline on CUDA machines: pip install cupy-cuda12x)")
    try:
        if cupy.cuda.runtime.getDeviceCount() == 0:
            return "cupy sees no CUDA device"
    except Exception as exc:  # no driver: cupy raises its own runtime error types
        return f"cupy sees no CUDA device ({type(exc).__name__})"
    return None


def open_devices() -> list["CupyDevice"]:
    import cupy

    return [CupyDevice(cupy, i) for i in range(cupy.cuda.runtime.getDeviceCount())]


class CupyDevice(Device):
    def __init__(self, cupy, index: int):
        self.cupy = cupy
        self.index = index
        props = cupy.cuda.runtime.getDeviceProperties(index)
        name = props["name"].decode() if isinstance(props["name"], bytes) else str(props["name"])
        self.info = DeviceInfo(
            slug=f"cupy:cuda:{index}", backend="cupy", name=name, vendor="NVIDIA", kind="gpu",
            api_version=f"cupy {cupy.__version__}",
            driver_version=str(cupy.cuda.runtime.driverGetVersion()),
            compute_units=props.get("multiProcessorCount"), global_mem_bytes=props.get("totalGlobalMem"),
            llc_bytes=props.get("l2CacheSize"), host_memory={"copy": None, **BASELINE_ONLY}, timer=TIMER,
            features={"pci_bus_id": pci.canonical(_bus_id(cupy, index))})

    def time(self, run) -> float:
        cp = self.cupy
        with cp.cuda.Device(self.index):
            start, end = cp.cuda.Event(), cp.cuda.Event()
            start.record()
            run()
            end.record()
            end.synchronize()
            return cp.cuda.get_elapsed_time(start, end) * 1e-3

    def synchronize(self) -> None:
        with self.cupy.cuda.Device(self.index):
            self.cupy.cuda.Device(self.index).synchronize()


def _bus_id(cupy, index: int) -> str | None:
    try:
        return cupy.cuda.Device(index).pci_bus_id
    except Exception:  # an old CuPy or a driver that will not say: the model-wide key stays
        return None
