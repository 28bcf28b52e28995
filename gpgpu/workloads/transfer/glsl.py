"""transfer in GL (moderngl plus raw GL through the device's function table): glBufferSubData /
glGetBufferSubData from pageable memory, glMapBufferRange per transfer, a glBufferStorage buffer
mapped once (persistent, coherent), and the overlap pipeline with fences (kernels/transfer/transfer.comp).

The device's timer on llvmpipe is wall clock around glFinish (the host's memcpy through a mapping
is inside it). Where the device timer is GL_TIME_ELAPSED (a GPU), a bandwidth cell is host-timed
instead (wall clock around the move and glFinish): the query does not see the host's part of
glBufferSubData or of a memcpy into a mapping, and on the H100 it made uploads read 1.6 to
52 TB/s, far above PCIe. A figure still above the cap reads as no transfer (zero_copy).
"""

from __future__ import annotations

import ctypes
import math
import weakref

import numpy as np

from gpgpu.backends.glsl import GL_COPY_WRITE_BUFFER, TIMER_QUERY, RawGL
from gpgpu.errors import GpgpuError, Skip
from gpgpu.workloads.spec import Cell, Launch
from gpgpu.workloads.transfer.launch import (
    Move,
    chunk_bounds,
    overlap_launch,
    poisoned,
    require_blocking_form,
    require_strategy,
    transfer_launch,
)

KERNEL_FILE = "transfer/transfer.comp"
GROUP = 256  # transfer.comp's local_size_x
GL_MAP_READ_BIT, GL_MAP_WRITE_BIT = 0x0001, 0x0002
GL_MAP_INVALIDATE_BUFFER_BIT, GL_MAP_UNSYNCHRONIZED_BIT = 0x0008, 0x0020
GL_MAP_PERSISTENT_BIT, GL_MAP_COHERENT_BIT = 0x0040, 0x0080
GL_SYNC_GPU_COMMANDS_COMPLETE, GL_SYNC_FLUSH_COMMANDS_BIT = 0x9117, 0x00000001
GL_ALREADY_SIGNALED, GL_CONDITION_SATISFIED = 0x911A, 0x911C
GL_SHADER_STORAGE_BUFFER_OFFSET_ALIGNMENT = 0x90DF
WAIT_NS = 10 * 10**9  # a fence not signalled in 10 s is a hung device, not a slow one
PERSISTENT = GL_MAP_READ_BIT | GL_MAP_WRITE_BIT | GL_MAP_PERSISTENT_BIT | GL_MAP_COHERENT_BIT

OFFERED = {
    "pageable": None, "mapped": None, "persistent": None,
    "svm-fine": "GL has no shared virtual memory",
}


class TransferGL(RawGL):
    """The device's raw GL table plus the entry points a transfer needs (maps, fences)."""

    _SIGNATURES = {
        **RawGL._SIGNATURES,
        "glUnmapBuffer": (ctypes.c_ubyte, (ctypes.c_uint,)),
        "glFenceSync": (ctypes.c_void_p, (ctypes.c_uint, ctypes.c_uint)),
        "glClientWaitSync": (ctypes.c_uint, (ctypes.c_void_p, ctypes.c_uint, ctypes.c_uint64)),
        "glDeleteSync": (None, (ctypes.c_void_p,)),
        "glFlush": (None, ()),
    }

    def wait(self, fence) -> None:
        status = self.glClientWaitSync(fence, GL_SYNC_FLUSH_COMMANDS_BIT, WAIT_NS)
        self.glDeleteSync(fence)
        if status not in (GL_ALREADY_SIGNALED, GL_CONDITION_SATISFIED):
            raise GpgpuError(f"glClientWaitSync returned {status:#x} (not signalled within {WAIT_NS / 1e9:g} s)")

    def fence(self):
        return self.glFenceSync(GL_SYNC_GPU_COMMANDS_COMPLETE, 0)


class Side:
    """The device, its raw GL, the fill shader, for one cell."""

    def __init__(self, device, cell: Cell, inputs: dict):
        device.collect()  # this context current, and the objects earlier cells dropped released in it
        self.device, self.ctx, self.gl = device, device.ctx, TransferGL()
        self.x, self.seed = inputs["x"], int(inputs["seed"][0])
        self.count, self.nbytes = self.x.size, self.x.nbytes
        self.blocking = cell.p.get("blocking", "yes") == "yes"
        self.align = self.gl.integer(GL_SHADER_STORAGE_BUFFER_OFFSET_ALIGNMENT) or 256
        self.slice = (device.info.max_alloc_bytes or 2**30) // self.align * self.align  # one SSBO binding at most

    def fill(self, buffer) -> None:
        """The pattern written by a shader, bound a slice at a time (an SSBO binding is at most
        GL_MAX_SHADER_STORAGE_BLOCK_SIZE: 128 MiB on llvmpipe)."""
        fill = self.device.build(KERNEL_FILE, {"KERNEL_FILL": 1})
        self.device.make_current()
        for offset in range(0, self.nbytes, self.slice):
            size = min(self.slice, self.nbytes - offset)
            buffer.bind_to_storage_buffer(0, offset=offset, size=size)
            fill.dispatch(math.ceil(size // 4 / GROUP), {}, count=size // 4, first=offset // 4, seed=self.seed)
        self.device.barrier()  # GL_ALL_BARRIER_BITS: the client-mapped bit included
        self.device.synchronize()

    def persistent(self):
        """A glBufferStorage buffer mapped once for reads and writes, persistent and coherent:
        (moderngl buffer, host view of the words); freed with the returned buffer."""
        gl = self.gl
        self.device.make_current()
        glo = ctypes.c_uint(0)
        gl.clear_errors()
        gl.glGenBuffers(1, ctypes.byref(glo))
        gl.glBindBuffer(GL_COPY_WRITE_BUFFER, glo.value)
        gl.glBufferStorage(GL_COPY_WRITE_BUFFER, self.nbytes, None, PERSISTENT)
        pointer = gl.glMapBufferRange(GL_COPY_WRITE_BUFFER, 0, self.nbytes, PERSISTENT)
        gl.glBindBuffer(GL_COPY_WRITE_BUFFER, 0)
        self.device.check_error("glBufferStorage / glMapBufferRange (persistent, coherent)")
        if not pointer:
            raise GpgpuError("glMapBufferRange returned NULL for a persistent mapping")
        buffer = self.ctx.external_buffer(glo.value, self.nbytes)
        weakref.finalize(buffer, self.device.delete_buffer, glo.value)
        view = np.ctypeslib.as_array((ctypes.c_uint32 * self.count).from_address(pointer))
        return buffer, view

    def through_map(self, buffer, flags: int, copy) -> None:
        """glMapBufferRange the whole buffer, `copy(pointer)`, glUnmapBuffer."""
        gl = self.gl
        self.device.make_current()
        gl.glBindBuffer(GL_COPY_WRITE_BUFFER, buffer.glo)
        pointer = gl.glMapBufferRange(GL_COPY_WRITE_BUFFER, 0, self.nbytes, flags)
        if not pointer:
            gl.glBindBuffer(GL_COPY_WRITE_BUFFER, 0)
            self.device.check_error(f"glMapBufferRange({flags:#x})")
            raise GpgpuError(f"glMapBufferRange({flags:#x}) returned NULL")
        copy(pointer)
        gl.glUnmapBuffer(GL_COPY_WRITE_BUFFER)
        gl.glBindBuffer(GL_COPY_WRITE_BUFFER, 0)

    def read(self, buffer) -> np.ndarray:
        return self.device.download(buffer, (self.count,), np.uint32)


# ---- bandwidth ------------------------------------------------------------------------------
def bandwidth(cell: Cell, device, inputs: dict) -> Launch:
    info = device.info
    offered = {**OFFERED, "persistent": None if info.features.get("buffer_storage") else info.host_memory["mapped"]}
    require_strategy(cell, info, offered)
    strategy, direction = cell.p["strategy"], cell.p["direction"]
    require_blocking_form(cell, NO_NONBLOCKING.get((strategy, direction)))
    side = Side(device, cell, inputs)
    move = {"pageable": pageable, "mapped": mapped, "persistent": persistent}[strategy](side, direction)
    move.keep = side
    # GL_TIME_ELAPSED sees only the GPU's part of a transfer: on the H100 uploads read up to 52 TB/s
    host_timed = info.timer == TIMER_QUERY
    return transfer_launch(cell, device, move, host_timed=host_timed, api="glsl", strategy=strategy,
                           direction=direction, blocking=cell.p["blocking"])


NO_NONBLOCKING = {
    ("pageable", "download"): "glGetBufferSubData returns only with the data: GL has no non-blocking read into "
                              "pageable memory (a persistent mapping and a fence is one)",
    ("mapped", "download"): "GL forbids GL_MAP_UNSYNCHRONIZED_BIT with GL_MAP_READ_BIT: a mapped read always waits",
    ("persistent", "upload"): "a memcpy into a coherent persistent mapping is the whole transfer: no call blocks",
}


def pageable(side: Side, direction: str) -> Move:
    ctx, device = side.ctx, side.device
    buffer = ctx.buffer(reserve=side.nbytes)
    if direction == "upload":
        buffer.write(poisoned(side.count))

        def upload():
            device.make_current()
            buffer.write(side.x)  # glBufferSubData: the source may be reused once it returns
            if side.blocking:
                ctx.finish()
        return Move(upload, lambda: side.read(buffer), "glBufferSubData" + (" + glFinish" if side.blocking else ""))
    host = poisoned(side.count)
    side.fill(buffer)

    def download():
        device.make_current()
        buffer.read_into(host)  # glGetBufferSubData
    return Move(download, lambda: host.copy(), "glGetBufferSubData into pageable memory")


def mapped(side: Side, direction: str) -> Move:
    """A mutable buffer mapped for each transfer (glMapBufferRange, memcpy, glUnmapBuffer); the
    non-blocking upload maps it unsynchronized (no implicit wait for the GPU's earlier use)."""
    ctx = side.ctx
    buffer = ctx.buffer(reserve=side.nbytes)
    nbytes = side.nbytes
    if direction == "upload":
        buffer.write(poisoned(side.count))
        flags = GL_MAP_WRITE_BIT | GL_MAP_INVALIDATE_BUFFER_BIT | (0 if side.blocking else GL_MAP_UNSYNCHRONIZED_BIT)
        source = side.x.ctypes.data
        upload = lambda: side.through_map(buffer, flags, lambda p: ctypes.memmove(p, source, nbytes))  # noqa: E731
        return Move(upload, lambda: side.read(buffer), f"glMapBufferRange({flags:#x}), memcpy, glUnmapBuffer")
    host = poisoned(side.count)
    side.fill(buffer)
    target = host.ctypes.data
    download = lambda: side.through_map(buffer, GL_MAP_READ_BIT, lambda p: ctypes.memmove(target, p, nbytes))  # noqa: E731
    return Move(download, lambda: host.copy(), "glMapBufferRange(READ), memcpy, glUnmapBuffer")


def persistent(side: Side, direction: str) -> Move:
    """glBufferStorage mapped once, persistent and coherent: an upload is a memcpy into the mapping
    (visible to every later command); a download waits for the GPU (glFinish, or a fence) and
    copies out of it."""
    buffer, view = side.persistent()
    gl, ctx, device = side.gl, side.ctx, side.device
    if direction == "upload":
        view.fill(0xFFFFFFFF)
        return Move(lambda: np.copyto(view, side.x), lambda: side.read(buffer),
                    "memcpy into a persistent coherent glBufferStorage mapping", keep=buffer)
    host = poisoned(side.count)
    side.fill(buffer)

    def download():
        device.make_current()
        if side.blocking:
            ctx.finish()
        else:
            gl.wait(gl.fence())
        np.copyto(host, view)
    return Move(download, lambda: host.copy(), ("glFinish" if side.blocking else "glFenceSync + glClientWaitSync")
                + ", memcpy out of a persistent coherent glBufferStorage mapping", keep=buffer)


# ---- overlap: the host's copies beside the GPU's work, ordered by fences ----------------------
def overlap(cell: Cell, device, inputs: dict) -> Launch:
    if cell.p["schedule"] == "out-of-order":
        raise Skip("GL has one command stream per context: no out-of-order queue (overlap is the host's "
                   "copies beside it, ordered by fences: schedule=overlapped)")
    if not device.info.features.get("buffer_storage"):
        raise Skip(f"the GL pipeline stages through persistent mappings: {device.info.host_memory['mapped']}")
    side = Side(device, cell, inputs)
    bounds = chunk_bounds(side.count, cell.p["chunks"])
    largest = max(stop - start for start, stop in bounds) * 4 + side.align
    device.check_storage(largest, "one chunk's binding")
    (d_in, v_in), (d_out, v_out) = side.persistent(), side.persistent()
    v_out.fill(0xFFFFFFFF)
    mix = device.build(KERNEL_FILE, {"KERNEL_MIX": 1})
    host = poisoned(side.count)

    def dispatch(start: int, stop: int) -> None:
        base = 4 * start // side.align * side.align
        size = 4 * stop - base
        d_in.bind_to_storage_buffer(1, offset=base, size=size)
        d_out.bind_to_storage_buffer(0, offset=base, size=size)
        mix.dispatch(math.ceil((stop - start) / GROUP), {}, count=stop - start, first=(4 * start - base) // 4)
        device.barrier()  # the shader's writes reach the coherent mapping

    def serial():
        device.make_current()
        for start, stop in bounds:
            np.copyto(v_in[start:stop], side.x[start:stop])
            dispatch(start, stop)
            side.ctx.finish()
            np.copyto(host[start:stop], v_out[start:stop])

    def overlapped():
        device.make_current()
        pending = None
        for start, stop in bounds:
            np.copyto(v_in[start:stop], side.x[start:stop])  # beside the GPU's previous chunk
            dispatch(start, stop)
            fence = side.gl.fence()
            side.gl.glFlush()
            if pending:
                finish_chunk(*pending)
            pending = (fence, start, stop)
        finish_chunk(*pending)

    def finish_chunk(fence, start: int, stop: int) -> None:
        side.gl.wait(fence)
        np.copyto(host[start:stop], v_out[start:stop])

    keep = (side, d_in, d_out)
    schedules = {"serial": Move(serial, lambda: host.copy(), "per chunk: memcpy in, dispatch, glFinish, memcpy out",
                                keep=keep),
                 "overlapped": Move(overlapped, lambda: host.copy(), "per chunk: memcpy in, dispatch, fence; the "
                                    "previous chunk's fence waited and copied out meanwhile", keep=keep)}
    return overlap_launch(cell, device, schedules, api="glsl", host="persistent coherent glBufferStorage mappings")


IMPLEMENTATIONS = {"bandwidth": bandwidth, "overlap": overlap}
UNSUPPORTED = {"unified": "GL has no unified memory (a persistent coherent mapping is strategy=persistent)"}
