"""What every backend module shares: the description of a device (DeviceInfo) and a small base
class. The contract a workload may rely on is written down in gpgpu/backends/contract.py.

A backend module (gpgpu/backends/<name>.py) provides:
    availability() -> str | None     None when usable, else the reason (missing extra, no driver...)
    open_devices() -> list[Device]
It knows nothing about workloads: it builds kernels, allocates buffers per host-memory strategy,
times one launch with its device timer and synchronizes.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import socket
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Callable

HOST_MEMORY_STRATEGIES = ("copy", "pinned", "mapped", "zero-copy", "svm")


@dataclass
class DeviceInfo:
    """A device seen through one backend, with the limits the harness and reports use."""

    slug: str  # backend:platform:device, e.g. opencl:pocl:cpu-rocketlake
    backend: str
    name: str
    vendor: str
    kind: str  # "cpu" or "gpu"
    api_version: str = ""
    driver_version: str = ""
    compute_units: int | None = None
    max_work_group_size: int | None = None
    max_work_item_sizes: list[int] | None = None
    max_dispatch: list[int] | None = None  # GL_MAX_COMPUTE_WORK_GROUP_COUNT and the like
    local_mem_bytes: int | None = None
    subgroup_width: int | None = None
    global_mem_bytes: int | None = None
    max_alloc_bytes: int | None = None
    llc_bytes: int | None = None
    features: dict[str, Any] = field(default_factory=dict)
    host_memory: dict[str, str | None] = field(default_factory=dict)  # strategy -> None | reason
    timer: str = ""
    extensions: list[str] = field(default_factory=list)
    # Launch axes that mean nothing on this device (axis -> reason): only one value runs there.
    ignored_axes: dict[str, str] = field(default_factory=dict)

    @property
    def hardware(self) -> str:
        """Key of the physical device, shared by every backend that drives it (device-wide best)."""
        if self.kind == "cpu":
            return "cpu:" + socket.gethostname()
        return "gpu:" + slugify(re.sub(r"/.*$", "", self.name))

    def fingerprint(self) -> str:
        """Changes when the device, its driver, its size or the host changes: compare checks it."""
        basis = [self.slug, self.name, self.driver_version, self.compute_units, socket.gethostname()]
        return hashlib.sha1(json.dumps(basis).encode()).hexdigest()[:16]

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> "DeviceInfo":
        return cls(**{k: v for k, v in data.items() if k in cls.__dataclass_fields__})

    def as_dict(self) -> dict[str, Any]:
        data = asdict(self)
        data["hardware"] = self.hardware
        data["fingerprint"] = self.fingerprint()
        return data


class Device:
    """One device of one backend: times launches and synchronizes; kernel backends also build
    kernels and own buffers (contract.KernelDevice)."""

    info: DeviceInfo

    def time(self, run: Callable[[], Any]) -> float:
        """Seconds one call of `run` took by this device's timer (`info.timer`)."""
        raise NotImplementedError

    def synchronize(self) -> None:
        raise NotImplementedError

    def close(self) -> None:
        """Release the context; the default has nothing to release."""

    def unlaunchable(self, error: BaseException) -> str | None:
        """Why a launch that raised `error` is one this device cannot take at all (a skip with
        that reason, as a launch shape over a limit is), or None for a real failure."""
        return None

    def context_lost(self, error: BaseException) -> str | None:
        """Why `error` leaves this device's context unusable for any later cell (CUDA's sticky
        errors: every later allocation and launch in the process fails), or None. The harness
        then fails this cell alone and measures the next one in a fresh worker process."""
        return None

    def reuse(self, key: tuple, make: Callable[[], Any], keep: int = 3) -> Any:
        """Device memory shared by consecutive cells, made once (untimed setup): the ceilings'
        working set is gigabytes on a CPU, where first-touching it costs seconds per cell."""
        cache = self.__dict__.setdefault("_reused", {})
        if key in cache:
            cache[key] = cache.pop(key)  # most recently used last: evict from the front
        else:
            while len(cache) >= keep:
                cache.pop(next(iter(cache)))
            cache[key] = make()
        return cache[key]

    def release_reused(self) -> None:
        """Drop the shared memory (the worker calls this when the workload changes)."""
        self.__dict__.pop("_reused", None)


def wall_time(run: Callable[[], Any], synchronize: Callable[[], None]) -> float:
    """Wall clock around one launch and a synchronize: the timer of host-executed backends."""
    synchronize()
    start = time.perf_counter()
    run()
    synchronize()
    return time.perf_counter() - start


def clock_for(device, host_timed: bool) -> Callable[[Callable[[], Any]], float]:
    """The device's own timer, or (`host_timed`: host work it cannot see) the wall clock around
    the call and a synchronize."""
    if host_timed:
        return lambda run: wall_time(run, device.synchronize)
    return device.time


def slugify(text: str) -> str:
    text = re.sub(r"\(R\)|\(TM\)|processor|corporation|\bcpu\b", "", text, flags=re.I)
    return re.sub(r"[^a-z0-9]+", "-", text.lower()).strip("-") or "device"


def host_llc_bytes() -> int | None:
    """Last-level cache of this host's CPU, from sysfs (None where it is not exposed)."""
    best = None
    for index in Path("/sys/devices/system/cpu/cpu0/cache").glob("index*"):
        try:
            size = (index / "size").read_text().strip()
        except OSError:
            continue
        units = {"K": 1024, "M": 1024**2, "G": 1024**3}
        value = int(size[:-1]) * units[size[-1]] if size[-1] in units else int(size)
        best = max(best or 0, value)
    return best


def define_items(defines: dict[str, object]) -> list[tuple[str, str]]:
    """Defines in a stable order, values as C text (bools become 0/1)."""
    out = []
    for key in sorted(defines):
        value = defines[key]
        out.append((key, str(int(value)) if isinstance(value, bool) else str(value)))
    return out


def source_hash(text: str, defines: dict[str, object], extra: str = "") -> str:
    basis = text + json.dumps(define_items(defines)) + extra
    return hashlib.sha256(basis.encode()).hexdigest()[:20]


def cache_dir(backend: str) -> Path:
    root = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache"))
    path = root / "gpgpu-bench" / backend
    path.mkdir(parents=True, exist_ok=True)
    return path
