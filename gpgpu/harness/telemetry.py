"""NVIDIA clocks, power, temperature and energy around each cell's timed launches, through NVML
(the `nvidia-ml-py` wheel, imported as `pynvml`).

A GPU that is hot or power-capped lowers its clocks, and a cell timed then is slower for a reason
that is not its code. As NVBench does, a cell is marked *throttled* when the SM clock fell below
THROTTLED_FRACTION of its maximum while it was timed. Energy comes from the driver's total-energy
counter (Volta and later) read before and after; where the driver has none, the cell says so.

Only NVIDIA GPUs are sampled. A device is matched to its NVML handle by its PCI bus id where the
backend reports one, else by being the only NVIDIA GPU NVML sees; with several and no bus id there
is no honest match and telemetry says why instead of guessing.
"""

from __future__ import annotations

import statistics
import threading
import time
from typing import Any

THROTTLED_FRACTION = 0.75  # NVBench's rule: SM clock below 75 % of its maximum
SAMPLE_INTERVAL_S = 0.005  # 200 Hz: NVML's clock and power readings refresh about this often


def nvidia_gpu(info) -> bool:
    return info.kind == "gpu" and "nvidia" in f"{info.vendor} {info.name}".lower()


def sampler_for(info, nvml: Any = None) -> tuple["Sampler | None", str]:
    """The sampler of a device (None for one NVML cannot watch) and, when None, why. `nvml` is
    the pynvml module (tests pass a fake)."""
    if not nvidia_gpu(info):
        return None, "not an NVIDIA GPU"
    if nvml is None:
        try:
            import pynvml as nvml
        except ImportError:
            return None, "nvidia-ml-py is not installed (pip install nvidia-ml-py)"
    try:
        nvml.nvmlInit()
        handle, why = _handle(nvml, info)
    except Exception as exc:  # no driver, no permission: the cells run without telemetry
        return None, f"NVML: {type(exc).__name__}: {exc}"
    return (Sampler(nvml, handle), "") if handle is not None else (None, why)


def _handle(nvml: Any, info) -> tuple[Any, str]:
    bus_id = info.features.get("pci_bus_id")
    unknown = ""
    if bus_id:
        try:
            return nvml.nvmlDeviceGetHandleByPciBusId(bus_id), ""
        except Exception as exc:  # an address the API misreports: the only GPU is still a true match
            unknown = f"NVML knows no GPU at {bus_id} ({type(exc).__name__}: {exc})"
    count = nvml.nvmlDeviceGetCount()
    if count == 1:
        return nvml.nvmlDeviceGetHandleByIndex(0), ""
    return None, unknown or f"NVML sees {count} GPUs and {info.slug} reports no PCI bus id to tell which it is"


class Sampler:
    """One device's NVML handle; `window()` samples in a thread while the cell is timed."""

    def __init__(self, nvml: Any, handle: Any):
        self.nvml, self.handle = nvml, handle
        self.max_sm_mhz = self._read(nvml.nvmlDeviceGetMaxClockInfo, handle, nvml.NVML_CLOCK_SM)
        self.max_mem_mhz = self._read(nvml.nvmlDeviceGetMaxClockInfo, handle, nvml.NVML_CLOCK_MEM)

    def window(self) -> "Window":
        return Window(self)

    def sample(self) -> dict[str, float | None]:
        nvml, h = self.nvml, self.handle
        power_mw = self._read(nvml.nvmlDeviceGetPowerUsage, h)
        return {"sm_mhz": self.sm_mhz(),
                "mem_mhz": self._read(nvml.nvmlDeviceGetClockInfo, h, nvml.NVML_CLOCK_MEM),
                "power_w": power_mw / 1e3 if power_mw is not None else None,
                "temperature_c": self._read(nvml.nvmlDeviceGetTemperature, h, nvml.NVML_TEMPERATURE_GPU)}

    def sm_mhz(self) -> float | None:
        """The SM clock now (None where the driver does not say)."""
        return self._read(self.nvml.nvmlDeviceGetClockInfo, self.handle, self.nvml.NVML_CLOCK_SM)

    def energy_j(self) -> float | None:
        millijoules = self._read(self.nvml.nvmlDeviceGetTotalEnergyConsumption, self.handle)
        return millijoules / 1e3 if millijoules is not None else None

    @staticmethod
    def _read(call, *args) -> Any:
        """One NVML reading; a query this GPU or driver does not support is None, not an error."""
        try:
            return call(*args)
        except Exception:
            return None


class Window:
    """Samples from `with` entry to exit (plus one at each end), and the energy counter's step."""

    def __init__(self, sampler: Sampler):
        self.sampler = sampler
        self.samples: list[dict[str, float | None]] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def __enter__(self) -> "Window":
        self._energy0, self._t0 = self.sampler.energy_j(), time.perf_counter()
        self.samples.append(self.sampler.sample())
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join()
        self.samples.append(self.sampler.sample())
        self.seconds = time.perf_counter() - self._t0
        end = self.sampler.energy_j()
        self.energy = end - self._energy0 if end is not None and self._energy0 is not None else None

    def _run(self) -> None:
        while not self._stop.wait(SAMPLE_INTERVAL_S):
            self.samples.append(self.sampler.sample())

    def summary(self, launches: int) -> dict[str, Any]:
        """What is stored with the cell: clock range against the maxima, power, temperature,
        energy (per launch: the window's energy over its launches, gaps between them included)."""
        def values(key):
            return [s[key] for s in self.samples if s.get(key) is not None]

        sm, mem, power, temp = values("sm_mhz"), values("mem_mhz"), values("power_w"), values("temperature_c")
        out: dict[str, Any] = {
            "samples": len(self.samples), "window_s": self.seconds,
            "sm_mhz": _range(sm), "sm_max_mhz": self.sampler.max_sm_mhz,
            "mem_mhz": _range(mem), "mem_max_mhz": self.sampler.max_mem_mhz,
            "power_w": _range(power), "temperature_c": _range(temp),
            "energy_j": self.energy,
            "energy_per_launch_j": self.energy / launches if self.energy is not None and launches else None,
        }
        if self.energy is None:
            out["energy_note"] = "the driver gives no total-energy counter for this GPU"
        out["throttled"] = throttled(sm, self.sampler.max_sm_mhz)
        return out


def _range(values: list[float]) -> dict[str, float] | None:
    if not values:
        return None
    return {"min": min(values), "median": statistics.median(values), "max": max(values)}


def throttled(sm_mhz: list[float], max_sm_mhz: float | None) -> str:
    """'' or why the cell counts as throttled: its SM clock fell below 75 % of the maximum."""
    if not sm_mhz or not max_sm_mhz:
        return ""
    low = min(sm_mhz)
    if low < THROTTLED_FRACTION * max_sm_mhz:
        return (f"SM clock fell to {low:.0f} MHz while timed, below {THROTTLED_FRACTION:.0%} of its "
                f"{max_sm_mhz:.0f} MHz maximum")
    return ""
