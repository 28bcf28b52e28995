"""The GL buffer paths: GL <-> Warp (registered with CUDA, or staged through host memory) and
GL <-> OpenCL (cl_khr_gl_sharing, or staged). The source is a GL storage buffer holding the input
(a compute shader's output in a frame), the destination a buffer of the other API, and `back`
fills a second GL buffer. GL calls make the GL peer's context current first."""

from __future__ import annotations

import numpy as np

from gpgpu.errors import Skip
from gpgpu.workloads.common import aligned_empty
from interop import gl_cl, gl_cuda, staged


class GLBuffers:
    """The GL side: the source holding x and a poisoned return buffer."""

    def __init__(self, gl, x: np.ndarray):
        self.gl, self.n = gl, x.size
        self.source = gl.empty((self.n,), np.float32)
        self.returned = gl.empty((self.n,), np.float32)
        gl.make_current()
        staged.host_to_gl(x, self.source)
        gl.fill(self.returned, np.nan, self.n)
        gl.synchronize()

    def read_returned(self) -> np.ndarray:
        return self.gl.download(self.returned, (self.n,), np.float32)


class GLWarpPath:
    """GL buffer <-> Warp array. registered: map the GL buffer into CUDA and copy on the device;
    staged: glGetBufferSubData into host memory (pinned on CUDA; the warp:cpu array's own memory on
    the CPU), then a copy to the device, and the reverse."""

    def __init__(self, device, gl, x: np.ndarray, mode: str):
        self.device, self.gl, self.x, self.mode = device, gl, x, mode
        if mode == "registered":
            reason = gl_cuda.unavailable(device.dev, gl.info.name)
            if reason:
                raise Skip(reason)
        self.buffers = GLBuffers(gl, x)
        self.target = device.empty((x.size,), np.float32)
        device.fill(self.target, np.nan)
        if mode == "registered":
            gl.make_current()
            self.source = gl_cuda.RegisteredBuffer(self.buffers.source, device.dev, read_only=True)
            self.returned = gl_cuda.RegisteredBuffer(self.buffers.returned, device.dev, write_discard=True)
        elif device.is_cuda:
            self.stage_array = device.wp.empty((x.size,), dtype=device.wp.float32, device="cpu", pinned=True)
            self.stage = self.stage_array.numpy()
        device.synchronize()

    def forward(self) -> None:
        self.gl.make_current()
        if self.mode == "registered":
            gl_cuda.gl_to_warp(self.source, self.target)
        elif not self.device.is_cuda:
            staged.gl_to_host(self.buffers.source, self.target.numpy())  # straight into the array's memory
        else:
            staged.gl_to_host(self.buffers.source, self.stage)
            self.device.wp.copy(self.target, self.stage_array)

    def back(self) -> None:
        gl = self.gl
        gl.make_current()
        if self.mode == "registered":
            gl_cuda.warp_to_gl(self.target, self.returned)
            return
        if self.device.is_cuda:
            self.device.wp.copy(self.stage_array, self.target)
            self.device.synchronize()
            staged.host_to_gl(self.stage, self.buffers.returned)
        else:
            self.device.synchronize()  # the array's last writer may still run
            staged.host_to_gl(self.target.numpy(), self.buffers.returned)
        gl.synchronize()

    def place_destination(self) -> None:
        staged.host_to_warp(self.x, self.target)

    def arrived(self) -> dict[str, np.ndarray]:
        self.device.synchronize()
        return {"forward": self.device.download(self.target, (self.x.size,), np.float32),
                "back": self.buffers.read_returned()}


class GLCLPath:
    """GL buffer <-> OpenCL buffer. sharing: an OpenCL context sharing the GL context's objects,
    the GL buffers acquired around a device copy; staged: glGetBufferSubData into host memory,
    then enqueue_copy, and the reverse."""

    def __init__(self, device, gl, x: np.ndarray, mode: str):
        self.device, self.gl, self.x, self.mode = device, gl, x, mode
        self.nbytes = x.nbytes
        if mode == "sharing":
            reason = gl_cl.device_reason(device.dev)
            if reason:
                raise Skip(reason)
        self.buffers = GLBuffers(gl, x)
        if mode == "sharing":
            gl.make_current()
            try:
                self.shared = gl_cl.SharedContext(device.dev)
            except RuntimeError as exc:
                raise Skip(str(exc)) from None
            cl = self.shared.cl
            self.queue = self.shared.queue
            self.target = cl.Buffer(self.shared.ctx, cl.mem_flags.READ_WRITE, max(self.nbytes, 4))
            self.source_shared = self.shared.wrap(self.buffers.source)
            self.returned_shared = self.shared.wrap(self.buffers.returned)
        else:
            self.queue = device.queue
            self.target = device.empty((x.size,), np.float32)
            self.stage = aligned_empty(x.size, np.float32)
        staged.host_to_cl(self.queue, np.full(x.size, np.nan, np.float32), self.target)

    def forward(self) -> None:
        self.gl.make_current()
        if self.mode == "sharing":
            self.gl.synchronize()  # without cl_khr_gl_event the GL work must be finished first
            self.shared.copy(self.target, self.source_shared, self.source_shared, self.nbytes)
            return
        staged.gl_to_host(self.buffers.source, self.stage)
        staged.host_to_cl(self.queue, self.stage, self.target, blocking=False)

    def back(self) -> None:
        if self.mode == "sharing":
            self.shared.copy(self.returned_shared, self.target, self.returned_shared, self.nbytes)
            return
        staged.cl_to_host(self.queue, self.target, self.stage)  # blocking: after any forward copy
        self.gl.make_current()
        staged.host_to_gl(self.stage, self.buffers.returned)
        self.gl.synchronize()

    def place_destination(self) -> None:
        staged.host_to_cl(self.queue, self.x, self.target)

    def arrived(self) -> dict[str, np.ndarray]:
        out = np.empty(self.x.size, np.float32)
        staged.cl_to_host(self.queue, self.target, out)
        return {"forward": out, "back": self.buffers.read_returned()}
