"""OpenCL through pyopencl: every platform and device (deduplicated), profiling-event timer,
kernel builds cached on disk with their parsed build report, host-memory strategies."""

from __future__ import annotations

import json
import math
import re
import warnings
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from gpgpu.backends import kernelsrc, missing_extra, pci
from gpgpu.backends.base import (
    Device,
    DeviceInfo,
    cache_dir,
    define_items,
    host_llc_bytes,
    slugify,
    source_hash,
)
from gpgpu.errors import KernelBuildError, Skip

TIMER = "opencl-profiling-event"
ZERO_COPY_ALIGNMENT = 128  # bytes: a float16 load and the CPU's cache line


def _cl():
    import pyopencl as cl

    return cl


def availability() -> str | None:
    try:
        cl = _cl()
    except ImportError:
        return missing_extra("opencl", "pyopencl")
    try:
        platforms = cl.get_platforms()
    except cl.Error as exc:
        return f"no OpenCL platform (ICD loader found none: {exc})"
    devices = [dev for p in platforms for dev in p.get_devices()]
    if not devices:
        return "OpenCL platforms have no devices"
    if all(cannot_build(dev) for dev in devices):
        return "no OpenCL device here can build a kernel: " + "; ".join(
            f"{dev.name.strip()} ({dev.platform.name.strip()} {dev.driver_version}): {cannot_build(dev)}"
            for dev in devices)
    return None


PROBE_SOURCE = "__kernel void probe(__global float* x) { x[get_global_id(0)] *= 2.0f; }"
_build_probe: dict[tuple, str | None] = {}  # per process: a device's answer does not change


def cannot_build(dev) -> str | None:
    """Why this device's compiler cannot build even a one-line kernel, or None. PoCL 3.0 (the
    pocl-binary-distribution wheel, LLVM 14) does not know CPUs newer than its LLVM (an AMD Zen 5,
    family 26, reads as "generic", which its code generator then rejects), so every kernel fails:
    such a device is left out, with this reason, rather than failing every cell."""
    key = (dev.platform.name, dev.name, dev.driver_version, dev.version)
    if key not in _build_probe:
        cl = _cl()
        try:
            with warnings.catch_warnings():  # a compiler's chatter (Intel's) is not this probe's business
                warnings.simplefilter("ignore")
                cl.Program(cl.Context([dev]), PROBE_SOURCE).build(cache_dir=False)
            _build_probe[key] = None
        except cl.Error as exc:
            log = str(exc)
            found = re.search(r"error: [^\n]*", log)
            why = found.group(0) if found else log.splitlines()[0][:200]
            if "unknown target CPU" in why:
                why += " (this PoCL's LLVM does not know the host CPU; a PoCL built on a newer LLVM does)"
            _build_probe[key] = why
    return _build_probe[key]


def open_devices() -> list["OpenCLDevice"]:
    cl = _cl()
    seen: set[tuple] = set()
    chosen: dict[object, tuple] = {}  # a CPU's slug, or a GPU's identity key -> (platform, device)
    for platform in cl.get_platforms():
        for dev in platform.get_devices():
            # NVIDIA's platform can be listed twice (ICD file and driver): same device, same key.
            key = (platform.vendor, dev.name, dev.driver_version, dev.global_mem_size,
                   _safe(lambda: dev.pci_bus_id_nv, None))
            if key in seen:
                continue
            seen.add(key)
            if cannot_build(dev) is not None:  # availability() names the ones left out
                continue
            # Two PoCLs (the pyopencl wheel's and Debian's) show one CPU as two CPU devices of one
            # slug: one hardware, so one device, the newer PoCL's (two would collide in the
            # results). GPUs of one model are told apart by their PCI address instead.
            one = device_slug(platform, dev) if dev.type & cl.device_type.CPU else key
            if one not in chosen or _version(dev.driver_version) > _version(chosen[one][1].driver_version):
                chosen[one] = (platform, dev)
    return [OpenCLDevice(platform, dev) for platform, dev in chosen.values()]


def _version(text: str) -> tuple[int, ...]:
    """"3.1+debian" -> (3, 1); "3.0-rc2" -> (3, 0): the leading dotted numbers."""
    found = re.match(r"\s*(\d+(?:\.\d+)*)", text)
    return tuple(int(part) for part in found.group(1).split(".")) if found else ()


def device_slug(platform, dev) -> str:
    kind = "cpu" if dev.type & _cl().device_type.CPU else "gpu"
    return f"opencl:{_platform_slug(platform)}:{_device_slug(dev, kind)}"


def _platform_slug(platform) -> str:
    name = platform.name.lower()
    if "portable computing language" in name or "pocl" in name:
        return "pocl"
    if "nvidia" in name:
        return "nvidia"
    return slugify(platform.vendor.split()[0])


def _device_slug(dev, kind: str) -> str:
    if kind == "cpu":
        # PoCL names its CPU target at the end of the version string (…-rocketlake).
        target = re.search(r"-([a-z0-9_]+)\s*$", dev.version.strip()) or re.search(
            r"HSTR: \S+-([a-z0-9_]+)", dev.version)
        return "cpu-" + (target.group(1) if target else slugify(dev.name))
    return slugify(dev.name.replace("NVIDIA", ""))


@dataclass
class BuiltProgram:
    """A built program plus what its build said about each kernel (registers on NVIDIA)."""

    program: Any
    source_path: str
    options: list[str]
    registers: dict[str, int] = field(default_factory=dict)
    from_cache: bool = False
    _kernels: dict[str, Any] = field(default_factory=dict)

    def kernel(self, name: str):
        if name not in self._kernels:
            self._kernels[name] = KernelForArguments(self.program, name)
        return self._kernels[name]


class KernelForArguments:
    """A program's kernel, called like a pyopencl kernel, keeping two kernel objects: one for calls
    with shared-virtual-memory pointers among the arguments, one for calls without. Once an
    argument was set by clSetKernelArgSVMPointer, NVIDIA's driver refuses a cl_mem in it again
    (INVALID_KERNEL_ARGS: on the H100 every cell after a host_memory=svm cell of the same program
    failed), so the two kinds of call never share an object. Anything else (work-group info, the
    kernel's name) is the plain object's."""

    def __init__(self, program, name: str):
        self._program, self._name = program, name
        self._svm_type = _cl().SVM  # resolved once: the call below is in every timed launch
        self.plain = getattr(program, name)
        self._with_svm = None

    def __call__(self, queue, global_size, local_size, *args, **kwargs):
        return self._for(args)(queue, global_size, local_size, *args, **kwargs)

    def _for(self, args):
        if not any(isinstance(a, self._svm_type) for a in args):
            return self.plain
        if self._with_svm is None:
            self._with_svm = _cl().Kernel(self._program, self._name)
        return self._with_svm

    def __getattr__(self, attr: str):
        return getattr(self.plain, attr)


class OpenCLDevice(Device):
    def __init__(self, platform, dev):
        cl = _cl()
        self.cl = cl
        self.platform = platform
        self.dev = dev
        self.ctx = cl.Context([dev])
        self.queue = cl.CommandQueue(self.ctx, dev, properties=cl.command_queue_properties.PROFILING_ENABLE)
        self.is_nvidia = "nvidia" in platform.name.lower()
        # PoCL keeps its own kernel cache, and asking it for a program's binaries makes it compile
        # every kernel of the program first (4.7 s of a 5.2 s cold reduce cell): no binary cache there
        self.binary_cache = "portable computing language" not in platform.name.lower()
        self._programs: dict[str, BuiltProgram] = {}
        self.info = self._describe()

    # ---- description -------------------------------------------------------------------
    def _describe(self) -> DeviceInfo:
        cl, dev = self.cl, self.dev
        kind = "cpu" if dev.type & cl.device_type.CPU else "gpu"
        ext = dev.extensions.split()
        svm_caps = _safe(lambda: dev.svm_capabilities, 0)
        features = {
            "fp64": "cl_khr_fp64" in ext,
            "subgroups": "cl_khr_subgroups" in ext or "cl_intel_subgroups" in ext,
            "float_atomics": "cl_ext_float_atomics" in ext,
            "images": bool(dev.image_support),
            "svm_coarse": bool(svm_caps & cl.device_svm_capabilities.COARSE_GRAIN_BUFFER),
            "svm_fine": bool(svm_caps & cl.device_svm_capabilities.FINE_GRAIN_BUFFER),
            "platform": self.platform.name,
            "platform_version": self.platform.version.strip(),
            "device_version": dev.version.strip(),
        }
        subgroup_width = None
        address = pci.opencl_address(dev)
        if address:
            features["pci_bus_id"] = address
        if self.is_nvidia:
            subgroup_width = _safe(lambda: dev.warp_size_nv, 32)
            features["compute_capability"] = _safe(
                lambda: f"{dev.compute_capability_major_nv}.{dev.compute_capability_minor_nv}", None)
            features["registers_per_block"] = _safe(lambda: dev.registers_per_block_nv, None)
        llc = _safe(lambda: dev.global_mem_cache_size, 0) or None
        if kind == "cpu":
            llc = max(llc or 0, host_llc_bytes() or 0) or None
        return DeviceInfo(
            slug=device_slug(self.platform, dev),
            backend="opencl",
            name=dev.name.strip(),
            vendor=dev.vendor.strip(),
            kind=kind,
            api_version=" ".join(dev.version.split()[:2]),  # "OpenCL 3.0"
            driver_version=f"{_platform_slug(self.platform)} {dev.driver_version}",
            compute_units=dev.max_compute_units,
            max_work_group_size=dev.max_work_group_size,
            max_work_item_sizes=list(dev.max_work_item_sizes),
            local_mem_bytes=dev.local_mem_size,
            subgroup_width=subgroup_width,
            global_mem_bytes=dev.global_mem_size,
            max_alloc_bytes=dev.max_mem_alloc_size,
            llc_bytes=llc,
            features=features,
            host_memory=self._host_memory(kind, features),
            timer=TIMER,
            extensions=ext,
        )

    @staticmethod
    def _host_memory(kind: str, features: dict) -> dict[str, str | None]:
        shared = "the device shares host memory, so pinned (ALLOC_HOST_PTR) staging is a plain copy"
        return {
            "copy": None,
            "pinned": shared if kind == "cpu" else None,
            "mapped": None,
            "zero-copy": None,
            "svm": None if features["svm_coarse"] else "device has no coarse-grain buffer SVM",
        }

    # ---- build ---------------------------------------------------------------------------
    def build(self, kernel: str, defines: dict[str, object]) -> BuiltProgram:
        source = kernelsrc.read(kernel)
        options = [f"-D{k}={v}" for k, v in define_items(defines)]
        options.append("-cl-std=CL3.0" if self.info.api_version.startswith("OpenCL 3") else "-cl-std=CL1.2")
        if self.is_nvidia:
            options.append("-cl-nv-verbose")
        key = source_hash(source, defines, self.info.fingerprint() + " ".join(options))
        if key in self._programs:
            return self._programs[key]
        cached = self._load_cached(key, kernel, options) if self.binary_cache else None
        built = cached or self._compile(key, source, kernel, options)
        self._programs[key] = built
        return built

    def _load_cached(self, key: str, kernel: str, options: list[str]) -> BuiltProgram | None:
        binary, report = cache_dir("opencl") / f"{key}.bin", cache_dir("opencl") / f"{key}.json"
        if not (binary.exists() and report.exists()):
            return None
        try:
            program = self.cl.Program(self.ctx, [self.dev], [binary.read_bytes()]).build()
            registers = json.loads(report.read_text())["registers"]
        except Exception:  # a stale or foreign binary: rebuild from source
            return None
        return BuiltProgram(program, str(kernelsrc.path(kernel)), options, registers, from_cache=True)

    def _compile(self, key: str, source: str, kernel: str, options: list[str]) -> BuiltProgram:
        cl = self.cl
        try:
            program = cl.Program(self.ctx, source).build(options=options, cache_dir=False)
        except cl.RuntimeError as exc:
            # pyopencl's message carries the compiler log of every device it built for
            raise KernelBuildError(str(kernelsrc.path(kernel)), options, str(exc)) from None
        log = program.get_build_info(self.dev, cl.program_build_info.LOG) or ""
        registers = parse_nv_registers(log)
        if not self.binary_cache:
            return BuiltProgram(program, str(kernelsrc.path(kernel)), options, registers)
        try:
            (cache_dir("opencl") / f"{key}.bin").write_bytes(program.binaries[0])
            (cache_dir("opencl") / f"{key}.json").write_text(json.dumps({"registers": registers}))
        except OSError:
            pass  # the cache is an optimisation only
        return BuiltProgram(program, str(kernelsrc.path(kernel)), options, registers)

    def kernel_report(self, built: BuiltProgram, name: str) -> dict[str, Any]:
        """What OpenCL reports about one compiled kernel on this device (occupancy inputs)."""
        info = self.cl.kernel_work_group_info
        k = built.kernel(name)
        reported = k.get_work_group_info(info.WORK_GROUP_SIZE, self.dev)
        declared = math.prod(k.get_work_group_info(info.COMPILE_WORK_GROUP_SIZE, self.dev))
        report = {
            "kernel": name,
            # A kernel built with reqd_work_group_size is launched at that size: NVIDIA's driver
            # reports 256 for nbody's tiled kernel built for 512 work-items with 32 registers,
            # which would skip every 512-wide cell. A driver that then refuses the launch fails
            # the cell with its error, visibly. (0 declared: the attribute is absent.)
            "max_work_group_size": max(reported, declared),
            "reported_work_group_size": reported,
            "preferred_multiple": k.get_work_group_info(info.PREFERRED_WORK_GROUP_SIZE_MULTIPLE, self.dev),
            "local_mem_bytes": k.get_work_group_info(info.LOCAL_MEM_SIZE, self.dev),
            "private_mem_bytes": k.get_work_group_info(info.PRIVATE_MEM_SIZE, self.dev),
        }
        if name in built.registers:
            report["registers"] = built.registers[name]
        return report

    # ---- timing --------------------------------------------------------------------------
    def time(self, run: Callable[[], Any]) -> float:
        events = run()
        events = events if isinstance(events, (list, tuple)) else [events]
        events[-1].wait()
        return (events[-1].profile.end - events[0].profile.start) * 1e-9

    def synchronize(self) -> None:
        self.queue.finish()

    # ---- buffers per host-memory strategy --------------------------------------------------
    def input_buffer(self, host: np.ndarray, strategy: str) -> "HostInput":
        reason = self.info.host_memory.get(strategy, f"unknown host-memory strategy {strategy!r}")
        if reason:
            raise Skip(f"host_memory={strategy}: {reason}")
        return HostInput(self, host, strategy)

    def empty(self, shape, dtype) -> Any:
        nbytes = int(np.prod(shape)) * np.dtype(dtype).itemsize
        return self.cl.Buffer(self.ctx, self.cl.mem_flags.READ_WRITE, max(nbytes, 4))

    def fill(self, buffer, value: float, count: int) -> Any:
        """Set `count` float32 values of the buffer to `value` on the device (resets, poisoning)."""
        return self.cl.enqueue_fill_buffer(self.queue, buffer, np.float32(value), 0, 4 * count)

    def download(self, buffer, shape, dtype, out: np.ndarray | None = None) -> np.ndarray:
        out = np.empty(shape, dtype=dtype) if out is None else out
        self.cl.enqueue_copy(self.queue, out, buffer, is_blocking=True)
        return out


class HostInput:
    """One read-only kernel input placed by a host-memory strategy.

    `arg` is what the kernel takes; `upload()` moves the host data to where the kernel reads it
    (the per-iteration host cost the end-to-end time measures)."""

    def __init__(self, device: OpenCLDevice, host: np.ndarray, strategy: str):
        cl, ctx, mf = device.cl, device.ctx, device.cl.mem_flags
        self.device, self.host, self.strategy = device, np.ascontiguousarray(host), strategy
        queue = device.queue
        nbytes = self.host.nbytes
        if strategy in ("copy", "pinned"):
            self.arg = cl.Buffer(ctx, mf.READ_ONLY, nbytes)
            if strategy == "pinned":
                self._pinned = cl.Buffer(ctx, mf.READ_ONLY | mf.ALLOC_HOST_PTR, nbytes)
                self._staging, _ = cl.enqueue_map_buffer(
                    queue, self._pinned, cl.map_flags.WRITE, 0, self.host.shape, self.host.dtype)
        elif strategy == "mapped":
            self.arg = cl.Buffer(ctx, mf.READ_ONLY | mf.ALLOC_HOST_PTR, nbytes)
        elif strategy == "zero-copy":
            # A zero-copy caller allocates aligned host memory (vector loads of 64 bytes need it);
            # an array that is not aligned is copied once, at placement, into one that is.
            if self.host.ctypes.data % ZERO_COPY_ALIGNMENT:
                aligned = np.empty(self.host.nbytes + ZERO_COPY_ALIGNMENT, np.uint8)
                start = -aligned.ctypes.data % ZERO_COPY_ALIGNMENT
                view = aligned[start:start + self.host.nbytes].view(self.host.dtype).reshape(self.host.shape)
                np.copyto(view, self.host)
                self.host = view
            self.arg = cl.Buffer(ctx, mf.READ_ONLY | mf.USE_HOST_PTR, hostbuf=self.host)
        elif strategy == "svm":
            self._svm_array = cl.csvm_empty(ctx, self.host.shape, self.host.dtype)
            self.arg = cl.SVM(self._svm_array)
        else:
            raise ValueError(f"unknown host-memory strategy {strategy!r}")
        self.upload()
        device.synchronize()

    def upload(self) -> None:
        cl, queue = self.device.cl, self.device.queue
        if self.strategy == "copy":
            cl.enqueue_copy(queue, self.arg, self.host, is_blocking=False)
        elif self.strategy == "pinned":
            np.copyto(self._staging, self.host)
            cl.enqueue_copy(queue, self.arg, self._staging, is_blocking=False)
        elif self.strategy == "mapped":
            view, _ = cl.enqueue_map_buffer(queue, self.arg, cl.map_flags.WRITE_INVALIDATE_REGION,
                                            0, self.host.shape, self.host.dtype)
            np.copyto(view, self.host)
            view.base.release(queue)
        elif self.strategy == "zero-copy":
            # The kernel reads the host array itself; map/unmap is the synchronization the
            # spec requires after host writes (free where memory is shared, a copy elsewhere).
            view, _ = cl.enqueue_map_buffer(queue, self.arg, cl.map_flags.WRITE, 0,
                                            self.host.shape, self.host.dtype)
            view.base.release(queue)
        elif self.strategy == "svm":
            with self.arg.map_rw(queue) as view:
                np.copyto(view, self.host)


_REG_ENTRY = re.compile(r"Compiling entry function '([^']+)'")
_REG_USED = re.compile(r"Used (\d+) registers")


def parse_nv_registers(log: str) -> dict[str, int]:
    """Registers per kernel from NVIDIA's `-cl-nv-verbose` build log (ptxas info lines)."""
    registers, current = {}, None
    for line in log.splitlines():
        entry = _REG_ENTRY.search(line)
        if entry:
            current = entry.group(1)
        used = _REG_USED.search(line)
        if used and current:
            registers[current] = int(used.group(1))
    return registers


def _safe(get: Callable[[], Any], default: Any) -> Any:
    try:
        return get()
    except Exception:
        return default
