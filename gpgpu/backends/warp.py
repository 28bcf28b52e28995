"""NVIDIA Warp: the `cpu` device and every `cuda:N`, CUDA-event timer (wall clock around a
synchronize on the CPU device), module loads wrapped as kernel builds, host-memory strategies.

Warp compiles a whole module per device and block_dim on first use and caches it on disk, so
`build` here means "load this kernel's module now", turning a compile error into
KernelBuildError. Kernels are Python objects (kernels/<w>/<w>_warp.py), not source files.
"""

from __future__ import annotations

import contextlib
import inspect
import os
import re
import tempfile
from typing import Any, Callable, Iterator, Sequence

import numpy as np

from gpgpu.backends import missing_extra, pci
from gpgpu.backends.base import Device, DeviceInfo, host_llc_bytes, wall_time
from gpgpu.errors import KernelBuildError, Skip

CUDA_TIMER = "warp-cuda-event"
CPU_TIMER = "wall+sync"
MIB = 2**20
# cudaError codes after which the context cannot be used again (cuda_runtime_api.h: illegal
# address, launch timeout, hardware stack error, illegal instruction, misaligned address, invalid
# address space, invalid pc, launch failure, cooperative launch too large, tensor memory leak)
STICKY_CUDA_ERRORS = {700, 702, 714, 715, 716, 717, 718, 719, 720, 721}
# L2 of the GH100 die (H100 and H200); Warp does not report cache sizes.
KNOWN_L2 = {"H100": 50 * MIB, "H200": 50 * MIB}

CPU_HOST_MEMORY = {
    "copy": None,
    "zero-copy": None,
    "pinned": "pinned host arrays need CUDA",
    "mapped": "Warp has no map/unmap of device arrays",
    "svm": "Warp has no shared virtual memory",
}
CUDA_HOST_MEMORY = {
    "copy": None,
    "pinned": None,
    "zero-copy": "Warp CUDA arrays cannot alias pageable NumPy memory",
    "mapped": "Warp has no map/unmap of device arrays",
    "svm": "Warp has no shared virtual memory",
}

_init_log = ""  # what Warp's native code printed while initializing (kept, not shown)
_ready = False


def _wp():
    """Import and initialize Warp on first use, with its console output kept out of ours."""
    global _init_log, _ready
    import warp as wp

    if hasattr(wp.config, "quiet"):  # older Warp releases
        wp.config.quiet = True
    if hasattr(wp, "LOG_WARNING"):  # module-load messages are INFO
        wp.config.log_level = wp.LOG_WARNING
    if not _ready:
        # The native library writes to fd 2 itself (e.g. "could not load the CUDA driver" on a
        # CPU-only host), which no config switch silences: capture it while init runs.
        with _captured_stderr() as captured:
            wp.init()
        _init_log, _ready = captured(), True
    return wp


@contextlib.contextmanager
def _captured_stderr() -> Iterator[Callable[[], str]]:
    """Redirect the process's stderr (fd 2) into a temporary file; yields a reader for it."""
    text = {"value": ""}
    try:
        saved = os.dup(2)
    except OSError:  # no fd 2 to redirect: nothing to capture
        yield lambda: ""
        return
    with tempfile.TemporaryFile(mode="w+b") as sink:
        os.dup2(sink.fileno(), 2)
        try:
            yield lambda: text["value"]
        finally:
            os.dup2(saved, 2)
            os.close(saved)
            sink.seek(0)
            text["value"] = sink.read().decode(errors="replace").strip()


def availability() -> str | None:
    try:
        import warp  # noqa: F401
    except ImportError:
        return missing_extra("warp", "warp-lang")
    try:
        wp = _wp()
        if not wp.get_devices():
            return "Warp sees no devices"
    except Exception as exc:  # a broken native library must read as a reason
        return f"Warp failed to initialize: {type(exc).__name__}: {exc}"
    return None


def open_devices() -> list["WarpDevice"]:
    """The CPU device and every CUDA device Warp sees, in Warp's order."""
    wp = _wp()
    return [WarpDevice(dev) for dev in wp.get_devices() if dev.is_cpu or dev.is_cuda]


def init_log() -> str:
    """What Warp's native library printed during initialization (empty if nothing)."""
    return _init_log


class WarpDevice(Device):
    """One Warp device. Kernels take wp.arrays; every launch names this device explicitly."""

    def __init__(self, dev):
        self.wp = _wp()
        self.dev = dev
        self.is_cuda = bool(dev.is_cuda)
        self._host_view: tuple | None = None  # (download's target, it wrapped as a CPU wp.array)
        self._events: tuple[Any, Any] | None = None
        self._loaded: set[tuple[str, int]] = set()
        self.info = self._describe()

    # ---- description -------------------------------------------------------------------
    def _describe(self) -> DeviceInfo:
        wp, dev = self.wp, self.dev
        version = getattr(wp.config, "version", getattr(wp, "__version__", "?"))
        common = dict(slug=f"warp:{dev.alias}", backend="warp", api_version=f"warp {version}",
                      extensions=[])
        if self.is_cuda:
            return DeviceInfo(
                **common,
                name=dev.name,
                vendor="NVIDIA",
                kind="gpu",
                driver_version=_cuda_versions(wp),
                compute_units=dev.sm_count,
                max_work_group_size=1024,
                max_work_item_sizes=[1024, 1024, 64],
                local_mem_bytes=getattr(dev, "max_shared_memory_per_block", None) or None,
                subgroup_width=32,
                global_mem_bytes=dev.total_memory or None,
                llc_bytes=next((v for k, v in KNOWN_L2.items() if k in dev.name), None),
                features={"arch": dev.arch, "compute_capability": f"{dev.arch // 10}.{dev.arch % 10}",
                          "tiles": True, "float_atomics": True, "fp64": True,
                          # tile reductions lower to warp shuffles + shared memory on CUDA
                          "subgroups": True,
                          "pageable_access": bool(getattr(dev, "is_cpu_memory_access_from_gpu_supported", False)),
                          "pci_bus_id": pci.canonical(getattr(dev, "pci_bus_id", None))},
                host_memory=dict(CUDA_HOST_MEMORY),
                timer=CUDA_TIMER,
            )
        return DeviceInfo(
            **common,
            name=_cpu_model() or dev.name,
            vendor=_cpu_vendor() or "",
            kind="cpu",
            driver_version=_llvm_version(wp),
            compute_units=os.cpu_count(),
            # Warp runs a CPU kernel on one thread: a work-group is one thread there.
            max_work_group_size=1,
            # dev.total_memory needs psutil (and warns without it): ask the OS directly
            global_mem_bytes=_safe_int(lambda: os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")),
            llc_bytes=host_llc_bytes(),
            features={"arch": 0, "tiles": True, "float_atomics": True, "fp64": True,
                      # tile reductions exist but run with an effective block_dim of 1
                      "subgroups": False, "cpu_block_dim": self.effective_block_dim(256)},
            host_memory=dict(CPU_HOST_MEMORY),
            timer=CPU_TIMER,
            ignored_axes={axis: f"warp:cpu runs a kernel on one thread: {axis} has no meaning there "
                                "(the first value swept runs)" for axis in ("local_size", "group")},
        )

    def effective_block_dim(self, requested: int) -> int:
        """The block_dim Warp really launches with: the request on CUDA, 1 on CPU (unless the
        experimental wp.config.enable_cpu_blocks is on, which this harness never sets)."""
        if self.is_cuda:
            return requested
        return requested if getattr(self.wp.config, "enable_cpu_blocks", False) else 1

    # ---- build -------------------------------------------------------------------------
    def build(self, kernel: Any, defines: dict[str, object] | None = None,
              block_dim: int | None = None) -> Any:
        """Compile and load `kernel`'s module for this device and block_dim (cached by Warp on
        disk); a compile error becomes KernelBuildError with Warp's message as the log."""
        block_dim = self.effective_block_dim(block_dim or (256 if self.is_cuda else 1))
        key = (kernel.module.name, block_dim)
        if key in self._loaded:
            return kernel
        options = [f"module={kernel.module.name}", f"block_dim={block_dim}"]
        options += [f"{k}={v}" for k, v in sorted((defines or {}).items())]
        try:
            with _captured_stderr() as captured:
                self.wp.load_module(kernel.module, device=self.dev, block_dim=block_dim)
        except Exception as exc:
            log = "\n".join(filter(None, [_exception_text(exc), captured()]))
            raise KernelBuildError(_kernel_path(kernel), options, log) from None
        self._loaded.add(key)
        return kernel

    def kernel_report(self, kernel: Any, name: str | None = None) -> dict[str, Any]:
        """Warp reports no per-kernel resources: the kernel's key and the block_dims it was
        loaded with on this device."""
        dims = sorted(b for module, b in self._loaded if module == kernel.module.name)
        return {"kernel": name or kernel.key, "module": kernel.module.name, "block_dims": dims}

    def launch(self, kernel: Any, dim: int | Sequence[int], inputs: Sequence[Any],
               block_dim: int, tiled: bool = False) -> Any:
        """Build if needed, then record one launch; the returned command's .launch() replays it
        with almost no Python overhead (what the timed callable calls)."""
        self.build(kernel, block_dim=block_dim)
        launcher = self.wp.launch_tiled if tiled else self.wp.launch
        return launcher(kernel, dim=dim, inputs=list(inputs), device=self.dev,
                        block_dim=block_dim, record_cmd=True)

    def unlaunchable(self, error: BaseException) -> str | None:
        """CUDA error 701: the kernel needs more registers (or shared memory) per thread than a
        block of this size can have. Warp gives no occupancy query before the launch (OpenCL's
        CL_KERNEL_WORK_GROUP_SIZE), so the refused launch is the test; the context stays usable."""
        text = str(error)
        if self.is_cuda and ("error 701" in text or "too many resources requested" in text):
            return ("the kernel needs more registers than a block of this size has on this GPU "
                    "(CUDA error 701: too many resources requested for launch)")
        return None

    def context_lost(self, error: BaseException) -> str | None:
        """CUDA's sticky errors (an illegal address, a launch failure, a trap): the context is
        corrupt and every later call in this process fails (on the H100 one cloth cell's error 700
        failed the next 33 Warp cells with "Failed to allocate")."""
        found = re.search(r"CUDA error (\d+)", str(error))
        if self.is_cuda and found and int(found.group(1)) in STICKY_CUDA_ERRORS:
            return f"CUDA error {found.group(1)} leaves the CUDA context unusable: the next cell gets a fresh process"
        return None

    # ---- timing ------------------------------------------------------------------------
    def time(self, run: Callable[[], Any]) -> float:
        if not self.is_cuda:
            return wall_time(run, self.synchronize)
        wp = self.wp
        if self._events is None:
            self._events = (wp.Event(self.dev, enable_timing=True), wp.Event(self.dev, enable_timing=True))
        start, end = self._events
        stream = self.dev.stream
        stream.record_event(start)
        run()
        stream.record_event(end)
        return wp.get_event_elapsed_time(start, end, synchronize=True) * 1e-3

    def synchronize(self) -> None:
        self.wp.synchronize_device(self.dev)

    # ---- buffers per host-memory strategy ----------------------------------------------
    def input_buffer(self, host: np.ndarray, strategy: str) -> "WarpInput":
        return WarpInput(self, host, strategy)

    def empty(self, shape, dtype) -> Any:
        wp = self.wp
        return wp.empty(shape, dtype=wp.dtype_from_numpy(np.dtype(dtype)), device=self.dev)

    def fill(self, array, value: float | np.ndarray, count: int | None = None) -> None:
        """Set the first `count` elements (all by default) to `value` on the device, a memset:
        the reset and NaN-poisoning step. A NumPy array instead of a value is copied over the
        start of the array."""
        wp = self.wp
        if isinstance(value, np.ndarray):
            pattern = np.ascontiguousarray(value.reshape(-1), dtype=wp.dtype_to_numpy(array.dtype))
            wp.copy(array, wp.array(pattern, device="cpu", copy=False), count=pattern.size)
            self.synchronize()  # the source is a temporary: let the copy finish first
            return
        target = array if count is None or count >= array.shape[0] else array[:count]
        target.fill_(value)

    def download(self, array, shape, dtype, out: np.ndarray | None = None) -> np.ndarray:
        if out is not None and self.is_cuda and self._copy_into(out, array):
            return out
        data = array.numpy()
        if out is not None:
            np.copyto(out.reshape(-1), data.reshape(-1).astype(dtype, copy=False))
            return out
        if self.is_cuda:  # already a fresh host copy
            return data.astype(dtype, copy=False).reshape(shape)
        return np.array(data, dtype=dtype, copy=True).reshape(shape)  # a view of live memory

    def _copy_into(self, out: np.ndarray, array) -> bool:
        """Copy a CUDA array straight into the host array `out` (wrapped once as a CPU wp.array
        without a copy), as benchmark_cloth_warp.py reads its positions back each frame. Where
        `out` does not match the array's bytes, False: download's general path, whose .numpy()
        allocates a host array every call (~1 ms a frame for 4 MB on an H100, measured
        2026-12-25, against 0.35 ms for the benchmark's copy into a standing array)."""
        wp = self.wp
        cached = self._host_view
        if cached is None or cached[0] is not out or cached[1].dtype != array.dtype:
            width = getattr(array.dtype, "_length_", 1)
            if (array.ndim != 1 or not out.flags.c_contiguous or out.dtype != np.float32
                    or array.dtype not in (wp.float32, wp.vec4) or out.size != array.size * width):
                return False
            host = wp.array(out.reshape((array.size, width)) if width > 1 else out.reshape(-1),
                            dtype=array.dtype, device="cpu", copy=False)
            cached = self._host_view = (out, host)  # the latest only: one cell's frame buffer
        wp.copy(cached[1], array)
        self.synchronize()
        return True

    def view(self, array, dtype) -> Any:
        """The same memory seen with another Warp dtype (float32 x 4n -> wp.vec4 x n)."""
        width = getattr(dtype, "_length_", 1)
        if width == 1:
            return array.view(dtype)
        return array.reshape((array.shape[0] // width, width)).view(dtype)


class WarpInput:
    """One read-only kernel input placed by a host-memory strategy.

    `arg` is the wp.array the kernel reads; `upload()` moves the host data to where the kernel
    reads it (the per-iteration host cost the end-to-end time measures)."""

    def __init__(self, device: WarpDevice, host: np.ndarray, strategy: str):
        wp = device.wp
        self.device, self.strategy = device, strategy
        self.host = np.ascontiguousarray(host)
        reason = device.info.host_memory.get(strategy, f"unknown host-memory strategy {strategy!r}")
        if reason:
            raise Skip(f"host_memory={strategy}: {reason}")
        dtype = wp.dtype_from_numpy(self.host.dtype)
        if strategy == "zero-copy":
            # CPU kernels read the NumPy array itself: nothing to move, ever.
            self.arg = wp.array(self.host, dtype=dtype, device="cpu", copy=False)
        else:
            self.arg = wp.empty(self.host.shape, dtype=dtype, device=device.dev)
            # A non-owning wp.array over the NumPy data: the copy source, built once.
            self._source = wp.array(self.host, dtype=dtype, device="cpu", copy=False)
            if strategy == "pinned":
                self._pinned = wp.empty(self.host.shape, dtype=dtype, device="cpu", pinned=True)
                self._staging = self._pinned.numpy()  # a view of the page-locked memory
        self.upload()
        device.synchronize()

    def upload(self) -> None:
        wp = self.device.wp
        if self.strategy == "copy":
            wp.copy(self.arg, self._source)
        elif self.strategy == "pinned":
            np.copyto(self._staging, self.host)
            wp.copy(self.arg, self._pinned)  # async DMA on the device's stream


def _cuda_versions(wp) -> str:
    parts = []
    for label, get in (("CUDA driver", "get_cuda_driver_version"), ("toolkit", "get_cuda_toolkit_version")):
        version = _safe(lambda: getattr(wp, get)(), None)
        if version:
            parts.append(f"{label} {'.'.join(str(v) for v in version)}")
    return " / ".join(parts)


def _llvm_version(wp) -> str:
    """The CPU code generator's version, where this Warp exposes it (not public in 1.19)."""
    get = getattr(wp, "get_llvm_version", None) or getattr(
        getattr(getattr(wp, "_src", None), "context", None), "get_llvm_version", None)
    version = _safe(get, None) if get else None
    return f"warp-clang LLVM {version}" if version else ""


def _cpuinfo(field_name: str) -> str | None:
    try:
        with open("/proc/cpuinfo") as handle:
            for line in handle:
                if line.split(":")[0].strip() == field_name:
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return None


def _cpu_model() -> str | None:
    """Warp names its CPU device after platform.processor(), often just 'x86_64'."""
    return _cpuinfo("model name")


def _cpu_vendor() -> str | None:
    return _cpuinfo("vendor_id")


def _kernel_path(kernel) -> str:
    try:
        return inspect.getsourcefile(kernel.func) or kernel.key
    except (TypeError, AttributeError):
        return getattr(kernel, "key", "?")


def _exception_text(exc: BaseException) -> str:
    lines, seen = [], set()
    while exc is not None and id(exc) not in seen:
        seen.add(id(exc))
        lines.append(f"{type(exc).__name__}: {exc}")
        exc = exc.__cause__ or exc.__context__
    return "\n".join(lines)


def _safe(get: Callable[[], Any], default: Any) -> Any:
    try:
        return get()
    except Exception:
        return default


def _safe_int(get: Callable[[], Any]) -> int | None:
    value = _safe(get, None)
    return int(value) if value else None
