"""GLSL compute shaders through moderngl on a standalone EGL context (OpenGL >= 4.3).

moderngl covers shaders, buffers, queries and barriers; what it lacks (limits absent from
ctx.info, immutable persistent-mapped storage, the linked program's local size) is called raw
through ctypes on the current context, with function pointers from eglGetProcAddress.
"""

from __future__ import annotations

import ctypes
import functools
import math
import os
import re
import weakref
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np

from gpgpu.backends import kernelsrc, missing_extra
from gpgpu.backends.base import (
    Device,
    DeviceInfo,
    define_items,
    host_llc_bytes,
    slugify,
    source_hash,
    wall_time,
)
from gpgpu.errors import GpgpuError, KernelBuildError, Skip

MIB = 2**20
EGL_HINT = "install libegl1 and libgl1-mesa-dri"
TIMER_QUERY, TIMER_WALL = "gl-time-elapsed", "wall+glFinish"
CALIBRATION_TARGET_S = 0.010
READBACK_CHUNK_BYTES = 64 * MIB  # the staging buffer's largest size (download streams through it)

# GL enums moderngl does not export.
GL_NO_ERROR = 0
GL_COPY_WRITE_BUFFER = 0x8F37
GL_R32F, GL_RED, GL_FLOAT = 0x822E, 0x1903, 0x1406
GL_R32UI, GL_RED_INTEGER, GL_UNSIGNED_INT = 0x8236, 0x8D94, 0x1405
GL_MAP_WRITE_BIT, GL_MAP_PERSISTENT_BIT, GL_MAP_COHERENT_BIT = 0x0002, 0x0040, 0x0080
GL_MAX_COMPUTE_SHARED_MEMORY_SIZE = 0x8262
GL_MAX_SHADER_STORAGE_BLOCK_SIZE = 0x90DE
GL_COMPUTE_WORK_GROUP_SIZE = 0x8267
GL_SUBGROUP_SIZE_KHR = 0x9532
GL_SUBGROUP_SUPPORTED_STAGES_KHR = 0x9533
GL_SUBGROUP_SUPPORTED_FEATURES_KHR = 0x9534
GL_SUBGROUP_FEATURE_ARITHMETIC_BIT_KHR = 0x04
GL_COMPUTE_SHADER_BIT = 0x20
GL_WARP_SIZE_NV, GL_SM_COUNT_NV = 0x9339, 0x933B
GL_GPU_MEMORY_INFO_DEDICATED_VIDMEM_NVX = 0x9047  # KiB

_BUSY_SHADER = """
#version 430
layout(local_size_x = 64) in;
layout(std430, binding = 0) buffer Sink { float sink[]; };
uniform uint iterations;
void main() {
    float a = float(gl_GlobalInvocationID.x) * 1e-6, b = 1.0;
    // a dependent, bounded chain (a -> 1, b -> 1000 a): no early exit, no overflow
    for (uint i = 0u; i < iterations; ++i) { a = a * 0.999 + 0.001; b = b * 0.999 + a; }
    sink[gl_GlobalInvocationID.x] = a + b;  // keeps the loop alive
}
"""
_BUSY_GROUPS = 64


def _moderngl():
    import moderngl

    return moderngl


def availability() -> str | None:
    """None when a GL >= 4.3 context can be made through EGL here, else the reason."""
    try:
        moderngl = _moderngl()
    except ImportError:
        return missing_extra("glsl", "moderngl")
    try:
        ctypes.CDLL("libEGL.so.1")
    except OSError:
        return f"libEGL.so.1 not found ({EGL_HINT})"
    try:
        # Ask for 4.3 itself: without `require`, NVIDIA's EGL hands out a 3.3 context.
        moderngl.create_standalone_context(require=430, backend="egl").release()
        return None
    except Exception as exc:
        first = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
    try:
        ctx = moderngl.create_standalone_context(backend="egl")
    except Exception:
        return f"no EGL OpenGL context: {first} ({EGL_HINT})"
    try:
        version = ctx.info["GL_VERSION"]
    finally:
        ctx.release()
    return f"OpenGL {version} found; compute shaders need OpenGL 4.3 ({first})"


def open_devices() -> list["GLSLDevice"]:
    """The default EGL device as one GLSL device (one standalone context)."""
    ctx = _moderngl().create_standalone_context(require=430, backend="egl")
    return [GLSLDevice(ctx)]


def in_context(method: Callable) -> Callable:
    """GL acts on whichever context is current, and opening a context makes it current: with two
    GL devices in one process (tests, a renderer beside a device) an entry point that did not make
    its own context current would read, write or dispatch in the other one (the other's buffer
    names, GL errors that are not its own). Every entry point of the device, its programs and
    its inputs goes through this."""
    @functools.wraps(method)
    def entered(self, *args, **kwargs):
        getattr(self, "device", self).make_current()
        return method(self, *args, **kwargs)
    return entered


# ---- raw GL through ctypes ------------------------------------------------------------------
class RawGL:
    """The few GL entry points moderngl does not wrap, bound to whatever context is current."""

    _SIGNATURES: dict[str, tuple[Any, tuple]] = {
        "glGetError": (ctypes.c_uint, ()),
        "glGetIntegerv": (None, (ctypes.c_uint, ctypes.POINTER(ctypes.c_int))),
        "glGetInteger64v": (None, (ctypes.c_uint, ctypes.POINTER(ctypes.c_int64))),
        "glGetProgramiv": (None, (ctypes.c_uint, ctypes.c_uint, ctypes.POINTER(ctypes.c_int))),
        "glGenBuffers": (None, (ctypes.c_int, ctypes.POINTER(ctypes.c_uint))),
        "glDeleteBuffers": (None, (ctypes.c_int, ctypes.POINTER(ctypes.c_uint))),
        "glBindBuffer": (None, (ctypes.c_uint, ctypes.c_uint)),
        "glBufferStorage": (None, (ctypes.c_uint, ctypes.c_ssize_t, ctypes.c_void_p,
                                    ctypes.c_uint)),
        "glClearBufferSubData": (None, (ctypes.c_uint, ctypes.c_uint, ctypes.c_ssize_t,
                                         ctypes.c_ssize_t, ctypes.c_uint, ctypes.c_uint,
                                         ctypes.c_void_p)),
        "glMapBufferRange": (ctypes.c_void_p, (ctypes.c_uint, ctypes.c_ssize_t, ctypes.c_ssize_t,
                                               ctypes.c_uint)),
    }

    def __init__(self) -> None:
        egl = ctypes.CDLL("libEGL.so.1")
        self._lookup = egl.eglGetProcAddress
        self._lookup.restype = ctypes.c_void_p
        self._lookup.argtypes = [ctypes.c_char_p]
        self._functions: dict[str, Any] = {}

    def __getattr__(self, name: str) -> Any:
        if name not in self._SIGNATURES:
            raise AttributeError(name)
        if name not in self._functions:
            address = self._lookup(name.encode())
            if not address:
                raise GpgpuError(f"GL entry point {name} not found through eglGetProcAddress")
            restype, argtypes = self._SIGNATURES[name]
            self._functions[name] = ctypes.CFUNCTYPE(restype, *argtypes)(address)
        return self._functions[name]

    def integer64(self, pname: int) -> int | None:
        """glGetInteger64v, or None where the enum is unknown to the driver."""
        self.clear_errors()
        value = ctypes.c_int64(0)
        self.glGetInteger64v(pname, ctypes.byref(value))
        return None if self.glGetError() != GL_NO_ERROR else int(value.value)

    def integer(self, pname: int) -> int | None:
        self.clear_errors()
        value = ctypes.c_int(0)
        self.glGetIntegerv(pname, ctypes.byref(value))
        return None if self.glGetError() != GL_NO_ERROR else int(value.value)

    def program_local_size(self, program: int) -> tuple[int, int, int]:
        """The local size the linked compute program declares (GL_COMPUTE_WORK_GROUP_SIZE)."""
        values = (ctypes.c_int * 3)()
        self.glGetProgramiv(program, GL_COMPUTE_WORK_GROUP_SIZE, values)
        return int(values[0]), int(values[1]), int(values[2])

    def clear_errors(self) -> None:
        for _ in range(64):  # bounded: a lost context can report errors forever
            if self.glGetError() == GL_NO_ERROR:
                return


# ---- built programs -------------------------------------------------------------------------
@dataclass
class GLSLProgram:
    """One linked compute shader and what is known about it for occupancy.

    GL reports the declared local size; it does not report shared-memory use, so `shared_bytes`
    is what the caller declared (None when it did not say)."""

    shader: Any
    device: "GLSLDevice"
    source_path: str
    options: str
    local_size: tuple[int, int, int]
    shared_bytes: int | None = None
    name: str = ""

    @in_context
    def dispatch(self, groups: int, buffers: dict[int, Any], **uniforms: int | float) -> None:
        """Launch `groups` work-groups, folded into a 2-D grid; the shader reads the real count
        from the `group_count` uniform and its flat group index from gl_WorkGroupID."""
        gx, gy = self.device.grid(groups)
        for binding, buffer in buffers.items():
            buffer.bind_to_storage_buffer(binding)
        self.set_uniforms(group_count=groups, **uniforms)
        self.run_groups(gx, gy, 1)

    def set_uniforms(self, **values: int | float) -> None:
        """Set uniforms the linker kept; one it removed (unused) is simply not there."""
        for name, value in values.items():
            member = self.shader.get(name, None)
            if member is not None:
                member.value = value

    @in_context
    def run_groups(self, gx: int, gy: int = 1, gz: int = 1) -> None:
        """glDispatchCompute as given, then glGetError: an oversized grid runs nothing and only
        sets GL_INVALID_VALUE, which must not pass for a result."""
        self.shader.run(gx, gy, gz)
        self.device.check_error(f"glDispatchCompute({gx}, {gy}, {gz}) of {self.name}",
                                f"GL_MAX_COMPUTE_WORK_GROUP_COUNT is "
                                f"{self.device.info.max_dispatch}")


# ---- the device -----------------------------------------------------------------------------
class GLSLDevice(Device):
    """One standalone GL context: builds compute shaders, dispatches, times, synchronizes."""

    def __init__(self, ctx: Any):
        self.ctx = ctx
        # moderngl's "auto" mode releases an object when Python drops it, in whichever context
        # is current then, which may be another device's: dropped objects are queued instead and
        # released here, with this context current, before each allocation (so cells never leak).
        ctx.gc_mode = "context_gc"
        self.gl = RawGL()
        self._open = True
        self._programs: dict[str, GLSLProgram] = {}
        self._readback = None  # download()'s staging buffer, made on first use
        self.info = self._describe()
        self._query = None
        self._calibrate_timer()

    # ---- description -------------------------------------------------------------------
    def _describe(self) -> DeviceInfo:
        info, gl = self.ctx.info, self.gl
        vendor, renderer = info["GL_VENDOR"].strip(), info["GL_RENDERER"].strip()
        extensions = sorted(self.ctx.extensions)
        kind = "cpu" if self._software_renderer() else "gpu"
        features = self._features(set(extensions))
        max_ssbo = gl.integer64(GL_MAX_SHADER_STORAGE_BLOCK_SIZE) or info.get(
            "GL_MAX_SHADER_STORAGE_BLOCK_SIZE")
        vidmem_kib = gl.integer(GL_GPU_MEMORY_INFO_DEDICATED_VIDMEM_NVX) if (
            "GL_NVX_gpu_memory_info" in extensions) else None
        return DeviceInfo(
            slug=f"glsl:{_vendor_slug(vendor)}:{_renderer_slug(renderer)}",
            backend="glsl",
            name=renderer,
            vendor=vendor,
            kind=kind,
            api_version=info["GL_VERSION"],
            driver_version=f"{info['GL_VERSION']} / {renderer}",
            compute_units=self._compute_units(kind, extensions),
            max_work_group_size=int(info["GL_MAX_COMPUTE_WORK_GROUP_INVOCATIONS"]),
            max_work_item_sizes=[int(v) for v in info["GL_MAX_COMPUTE_WORK_GROUP_SIZE"]],
            max_dispatch=[int(v) for v in info["GL_MAX_COMPUTE_WORK_GROUP_COUNT"]],
            local_mem_bytes=gl.integer64(GL_MAX_COMPUTE_SHARED_MEMORY_SIZE),
            subgroup_width=features.pop("_subgroup_width", None),
            global_mem_bytes=vidmem_kib * 1024 if vidmem_kib else None,
            max_alloc_bytes=int(max_ssbo) if max_ssbo else None,
            llc_bytes=host_llc_bytes() if kind == "cpu" else None,
            features=features,
            host_memory=_host_memory(features),
            timer="",  # set by the calibration
            extensions=extensions,
        )

    def _features(self, extensions: set[str]) -> dict[str, Any]:
        subgroups, width = False, None
        if "GL_KHR_shader_subgroup" in extensions:
            stages = self.gl.integer(GL_SUBGROUP_SUPPORTED_STAGES_KHR) or 0
            ops = self.gl.integer(GL_SUBGROUP_SUPPORTED_FEATURES_KHR) or 0
            subgroups = bool(stages & GL_COMPUTE_SHADER_BIT
                             and ops & GL_SUBGROUP_FEATURE_ARITHMETIC_BIT_KHR)
            width = self.gl.integer(GL_SUBGROUP_SIZE_KHR)
        elif "GL_NV_shader_thread_group" in extensions:
            width = self.gl.integer(GL_WARP_SIZE_NV)
        return {
            "subgroups": subgroups,
            # Mesa's software rasterizers end every shader loop after 65535 iterations (a guard
            # against hangs), so no invocation can wait on another group for long
            "loop_limit": 65535 if self._software_renderer() else None,
            "float_atomics": "GL_NV_shader_atomic_float" in extensions,
            "buffer_storage": "GL_ARB_buffer_storage" in extensions,
            "images": True,
            "_subgroup_width": width,
        }

    def _software_renderer(self) -> bool:
        return bool(re.search(r"llvmpipe|softpipe|swrast", self.ctx.info["GL_RENDERER"], re.I))

    def _compute_units(self, kind: str, extensions: list[str]) -> int | None:
        if "GL_NV_shader_thread_group" in extensions:
            return self.gl.integer(GL_SM_COUNT_NV)
        if kind == "cpu":
            # llvmpipe runs one thread per CPU unless LP_NUM_THREADS says otherwise.
            return int(os.environ.get("LP_NUM_THREADS") or os.cpu_count() or 1)
        return None

    # ---- timing ------------------------------------------------------------------------
    def _calibrate_timer(self) -> None:
        """Keep GL_TIME_ELAPSED only if it agrees (within 2x) with wall clock around glFinish on
        a ~10 ms kernel: llvmpipe's query reads ~0 for compute."""
        busy = self.ctx.compute_shader(_BUSY_SHADER)
        sink = self.ctx.buffer(reserve=_BUSY_GROUPS * 64 * 4)
        sink.bind_to_storage_buffer(0)
        iterations, wall = 256, 0.0
        busy["iterations"] = iterations
        wall_time(lambda: busy.run(_BUSY_GROUPS), self.ctx.finish)  # llvmpipe JIT-compiles here
        for _ in range(24):  # doubling until the kernel takes the target time
            busy["iterations"] = iterations
            wall = wall_time(lambda: busy.run(_BUSY_GROUPS), self.ctx.finish)
            if wall >= CALIBRATION_TARGET_S:
                break
            iterations *= 2
        query = self.ctx.query(time=True)
        self.ctx.finish()
        with query:
            busy.run(_BUSY_GROUPS)
        query_s = query.elapsed * 1e-9
        wall = wall_time(lambda: busy.run(_BUSY_GROUPS), self.ctx.finish)
        keep = wall > 0 and 0.5 <= query_s / wall <= 2.0
        self.check_error("timer calibration")
        self._query = query if keep else None
        self.info.timer = TIMER_QUERY if keep else TIMER_WALL
        self.info.features["timer_calibration"] = {"query_s": query_s, "wall_s": wall,
                                                   "iterations": iterations}
        sink.release()
        busy.release()

    def make_current(self) -> None:
        """This device's context current (cheap: ~0.4 us on llvmpipe); see `in_context`."""
        self.ctx.__enter__()

    def collect(self) -> None:
        """Release the GL objects Python dropped, in this context."""
        self.make_current()
        dropped = self.ctx.objects
        while dropped:
            obj = dropped.popleft()
            # moderngl queues an object released by hand too, as its placeholder: skip those
            if hasattr(obj, "release"):
                obj.release()

    @in_context
    def time(self, run: Callable[[], Any]) -> float:
        """Seconds one call of `run` took by `info.timer`."""
        if self._query is None:
            return wall_time(run, self.synchronize)
        with self._query:
            run()
        return self._query.elapsed * 1e-9

    @in_context
    def synchronize(self) -> None:
        self.ctx.finish()

    @in_context
    def barrier(self) -> None:
        """glMemoryBarrier(ALL): shader writes become visible to the next pass and to reads."""
        self.ctx.memory_barrier()

    @in_context
    def check_error(self, what: str, hint: str = "") -> None:
        """Raise on any GL error since the last check (moderngl's ctx.error reads glGetError)."""
        error = self.ctx.error
        if error != "GL_NO_ERROR":
            raise GpgpuError(f"GL error {error} after {what}" + (f" ({hint})" if hint else ""))

    def grid(self, groups: int) -> tuple[int, int]:
        """A 2-D dispatch holding `groups` work-groups within GL_MAX_COMPUTE_WORK_GROUP_COUNT."""
        max_x, max_y = self.info.max_dispatch[0], self.info.max_dispatch[1]
        gx = max(1, min(groups, max_x))
        gy = math.ceil(groups / gx)
        if gy > max_y:
            raise Skip(f"{groups} work-groups exceed a {max_x} x {max_y} dispatch "
                       "(GL_MAX_COMPUTE_WORK_GROUP_COUNT)")
        return gx, gy

    # ---- build -------------------------------------------------------------------------
    def build(self, kernel: str, defines: dict[str, object],
              shared_bytes: int | None = None) -> GLSLProgram:
        """Compile kernels/<kernel> with the defines injected after #version (cached by source
        hash). `shared_bytes` is the shared memory the selected entry declares, for occupancy."""
        self.collect()
        source = kernelsrc.glsl_with_defines(kernelsrc.read(kernel), define_items(defines))
        options = " ".join(f"{k}={v}" for k, v in define_items(defines))
        key = source_hash(source, defines, self.info.fingerprint())
        if key not in self._programs:
            self._programs[key] = self._compile(source, kernel, options, defines, shared_bytes)
        return self._programs[key]

    def _compile(self, source: str, kernel: str, options: str, defines: dict[str, object],
                 shared_bytes: int | None) -> GLSLProgram:
        moderngl = _moderngl()
        path = str(kernelsrc.path(kernel))
        try:
            shader = self.ctx.compute_shader(source)
        except moderngl.Error as exc:
            self.gl.clear_errors()
            raise KernelBuildError(path, options, str(exc)) from None
        entry = next((k for k in defines if k.startswith("KERNEL_")), "")
        return GLSLProgram(shader, self, path, options, self.gl.program_local_size(shader.glo),
                           shared_bytes, name=f"{kernel}:{entry}" if entry else kernel)

    @in_context
    def kernel_report(self, program: GLSLProgram, name: str | None = None) -> dict[str, Any]:
        """What is known about one compiled shader against the GL_MAX_COMPUTE_* limits."""
        return {
            "kernel": name or program.name,
            "declared_local_size": list(program.local_size),
            "shared_bytes": program.shared_bytes,
            "max_work_group_invocations": self.info.max_work_group_size,
            "max_shared_bytes": self.info.local_mem_bytes,
        }

    def require_loop(self, iterations: int, what: str) -> None:
        """A shader whose outermost loop would run past the driver's loop limit (Mesa's software
        rasterizers end it there, silently, counting the nested loops' iterations too) is a
        skip with the reason, not a wrong result."""
        limit = self.info.features.get("loop_limit")
        if limit and iterations > limit:
            raise Skip(f"{what} runs about {iterations} loop iterations in one invocation; {self.info.name} ends "
                       f"every shader loop after {limit}")

    # ---- buffers -----------------------------------------------------------------------
    def check_storage(self, nbytes: int, what: str) -> None:
        """An SSBO bound over GL_MAX_SHADER_STORAGE_BLOCK_SIZE cannot be read whole: skip."""
        limit = self.info.max_alloc_bytes
        if limit and nbytes > limit:
            raise Skip(f"{what} of {nbytes / MIB:g} MiB exceeds GL_MAX_SHADER_STORAGE_BLOCK_SIZE "
                       f"({limit / MIB:g} MiB)")

    def input_buffer(self, host: np.ndarray, strategy: str) -> "HostInput":
        self.collect()
        return HostInput(self, host, strategy)

    def empty(self, shape, dtype) -> Any:
        self.collect()
        nbytes = int(np.prod(shape)) * np.dtype(dtype).itemsize
        self.check_storage(nbytes, "buffer")
        return self.ctx.buffer(reserve=max(nbytes, 4))

    @in_context
    def fill(self, buffer, value: float, count: int) -> None:
        """Set `count` float32 values of the buffer to `value` on the device (resets, poisoning):
        glClearBufferSubData, so nothing crosses from the host but the one value."""
        self.barrier()  # earlier shader writes must land before the overwrite
        pattern = ctypes.c_float(value)
        self.gl.glBindBuffer(GL_COPY_WRITE_BUFFER, buffer.glo)
        self.gl.glClearBufferSubData(GL_COPY_WRITE_BUFFER, GL_R32F, 0, 4 * count, GL_RED, GL_FLOAT,
                                     ctypes.byref(pattern))
        self.gl.glBindBuffer(GL_COPY_WRITE_BUFFER, 0)
        self.check_error(f"glClearBufferSubData of {count} floats")

    @in_context
    def fill_uint(self, buffer, value: int, count: int) -> None:
        """Set `count` uint32 words of the buffer to `value` (poisoning integer storage, e.g. 0xFFFFFFFF
        over packed RGBA8), as `fill` does for floats."""
        self.barrier()
        pattern = ctypes.c_uint32(value)
        self.gl.glBindBuffer(GL_COPY_WRITE_BUFFER, buffer.glo)
        self.gl.glClearBufferSubData(GL_COPY_WRITE_BUFFER, GL_R32UI, 0, 4 * count, GL_RED_INTEGER,
                                     GL_UNSIGNED_INT, ctypes.byref(pattern))
        self.gl.glBindBuffer(GL_COPY_WRITE_BUFFER, 0)
        self.check_error(f"glClearBufferSubData of {count} uint32 words")

    @in_context
    def bind_table(self, values: np.ndarray, mode: str, ssbo_binding: int,
                   ubo_binding: int) -> Callable[[], None]:
        """A small float table (weights, a mask) where the shader's mode reads it: nothing for
        "compile-time" constants, a storage buffer for "global", a uniform block for "constant".
        Returns what binds it before a dispatch."""
        if mode == "compile-time":
            return lambda: None  # baked into the shader source
        if mode == "global":
            ssbo = self.input_buffer(values, "copy")
            return lambda: ssbo.arg.bind_to_storage_buffer(ssbo_binding)
        # std140 vec4 array: pad the values to a whole number of vec4s
        padded = np.zeros(-(-len(values) // 4) * 4, np.float32)
        padded[:len(values)] = values
        ubo = self.ctx.buffer(padded.tobytes())
        return lambda: ubo.bind_to_uniform_block(ubo_binding)

    @in_context
    def download(self, buffer, shape, dtype, out: np.ndarray | None = None) -> np.ndarray:
        """Read a device buffer back through a staging buffer, never mapping it for reading.

        moderngl's read_into maps a buffer with GL_MAP_READ_BIT, and NVIDIA's GL driver may move a
        buffer the host maps for reading from video to host memory (its "copied/moved from VIDEO
        memory to HOST memory" performance message), after which shader accesses cross PCIe.
        Only the staging buffer is mapped; streaming in chunks bounds its size (and reads
        persistent mappings too, which GL cannot map again to read). Whether this is what kept
        GLSL blur slow on the H100 is what benchmarks/gpu-box/gl_residency.py asks the box."""
        out = np.empty(shape, dtype=dtype) if out is None else out
        self.barrier()
        flat = out.reshape(-1).view(np.uint8)
        for offset in range(0, out.nbytes, READBACK_CHUNK_BYTES):
            size = min(READBACK_CHUNK_BYTES, out.nbytes - offset)
            staged = self._staging(size)
            self.ctx.copy_buffer(staged, buffer, size=size, read_offset=offset)
            staged.read_into(flat[offset:offset + size], size=size)
        return out

    def _staging(self, nbytes: int) -> Any:
        """The device's one readback buffer, grown to at least `nbytes` (at most one chunk)."""
        if self._readback is None or self._readback.size < nbytes:
            if self._readback is not None:
                self._readback.release()
            self._readback = self.ctx.buffer(reserve=max(nbytes, 4), dynamic=True)
        return self._readback

    @in_context
    def mapped_buffer(self, nbytes: int) -> tuple[Any, np.ndarray, int]:
        """Immutable storage mapped once for persistent, coherent writes (GL_ARB_buffer_storage).

        moderngl allocates with glBufferData, so the store is made raw and wrapped as an external
        buffer. moderngl never deletes an external buffer: the caller owns the returned GL name
        and frees it with delete_buffer (which also unmaps it)."""
        gl = self.gl
        flags = GL_MAP_WRITE_BIT | GL_MAP_PERSISTENT_BIT | GL_MAP_COHERENT_BIT
        glo = ctypes.c_uint(0)
        gl.clear_errors()
        gl.glGenBuffers(1, ctypes.byref(glo))
        gl.glBindBuffer(GL_COPY_WRITE_BUFFER, glo.value)
        gl.glBufferStorage(GL_COPY_WRITE_BUFFER, nbytes, None, flags)
        pointer = gl.glMapBufferRange(GL_COPY_WRITE_BUFFER, 0, nbytes, flags)
        gl.glBindBuffer(GL_COPY_WRITE_BUFFER, 0)
        buffer = self.ctx.external_buffer(glo.value, nbytes)
        self.check_error("glBufferStorage / glMapBufferRange of a mapped input")
        if not pointer:
            raise GpgpuError("glMapBufferRange returned NULL for a persistent mapping")
        view = np.ctypeslib.as_array((ctypes.c_uint8 * nbytes).from_address(pointer))
        return buffer, view, glo.value

    def delete_buffer(self, glo: int) -> None:
        """glDeleteBuffers on a name this backend made; a no-op once the context is closed."""
        if self._open:
            with self.ctx:  # a finalizer runs at any moment: give the current context back after
                self.gl.glDeleteBuffers(1, ctypes.byref(ctypes.c_uint(glo)))

    def close(self) -> None:
        self._programs.clear()
        self._readback = None
        self.collect()
        self._open = False
        self.ctx.release()


class HostInput:
    """One read-only kernel input placed by a host-memory strategy.

    `arg` is the buffer the shader binds; `upload()` moves the host data to where it reads it
    (the per-iteration host cost the end-to-end time measures)."""

    def __init__(self, device: GLSLDevice, host: np.ndarray, strategy: str):
        self.device, self.host, self.strategy = device, np.ascontiguousarray(host), strategy
        reason = device.info.host_memory.get(strategy, f"unknown host-memory strategy {strategy!r}")
        if reason:
            raise Skip(f"host_memory={strategy}: {reason}")
        nbytes = self.host.nbytes
        device.check_storage(nbytes, "input")
        if strategy == "copy":
            self.arg = device.ctx.buffer(reserve=nbytes)
        else:
            self.arg, raw, glo = device.mapped_buffer(nbytes)
            self._view = raw.view(self.host.dtype).reshape(self.host.shape)
            # The mapping lives as long as this input: the view must never outlive the store.
            weakref.finalize(self, device.delete_buffer, glo)
        self.upload()
        device.synchronize()

    @in_context
    def upload(self) -> None:
        if self.strategy == "copy":
            self.arg.write(self.host)
        else:
            # Coherent mapping: the writes are visible to the GL commands issued after them.
            np.copyto(self._view, self.host)


def _host_memory(features: dict[str, Any]) -> dict[str, str | None]:
    return {
        "copy": None,
        "mapped": None if features["buffer_storage"]
        else "no GL_ARB_buffer_storage (persistent mapping)",
        "pinned": "GL has no pinned host allocations (use mapped)",
        "zero-copy": "GL cannot wrap host memory in a buffer (GL_AMD_pinned_memory aside)",
        "svm": "GL has no shared virtual memory",
    }


def _vendor_slug(vendor: str) -> str:
    first = re.split(r"[\s/]+", vendor.strip())[0] if vendor.strip() else "unknown"
    return slugify(first)


def _renderer_slug(renderer: str) -> str:
    # "llvmpipe (LLVM 15.0.6, 256 bits)" -> llvmpipe
    # "NVIDIA H100 80GB HBM3/PCIe/SSE2" -> h100-80gb-hbm3
    name = re.sub(r"\s*\(.*?\)", "", renderer)
    name = re.sub(r"/.*$", "", name)
    name = re.sub(r"\bNVIDIA\b", "", name, flags=re.I)
    return slugify(name)
