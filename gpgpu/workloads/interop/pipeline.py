"""The particle pipeline: particles stepped in OpenCL or Warp (kernels/interop/points.cl,
points_warp.py: free fall in the box with bouncing walls, float4 positions), the positions handed to
a GL vertex buffer by the cell's `strategy`, drawn as points into an offscreen framebuffer
(interop/frames.py) and read back; the check writes the frame as a PNG and reads it again.

`stage` is what one timed run does: `step` (the simulation alone), `handoff` (positions -> vertex
buffer, finished on the GL side), `render` (draw + glReadPixels), `frame` (all three), so a run
shows the hand-off's cost beside the step's."""

from __future__ import annotations

import tempfile
from pathlib import Path
from typing import Any, Callable

import numpy as np

from gpgpu.backends import kernelsrc
from gpgpu.errors import Skip
from gpgpu.workloads.interop import peers
from gpgpu.workloads.interop.handoff import opencl_bracket
from gpgpu.workloads.spec import Cell, Launch, Traffic
from interop import files, frames, gl_cl, gl_cuda, staged

DT, GRAVITY, RESTITUTION = 1.0 / 240.0, 1.0, 1.0  # elastic walls: the particles never settle
OWN_STRATEGY = {"opencl": ("staged", "sharing"), "warp": ("staged", "registered")}
WHY_NOT = {"registered": "wp.RegisteredGLBuffer is Warp's (CUDA): an OpenCL simulation hands off by "
                         "cl_khr_gl_sharing or staged",
           "sharing": "cl_khr_gl_sharing is OpenCL's: a Warp simulation hands off by wp.RegisteredGLBuffer or staged"}


# ---- the simulations --------------------------------------------------------------------------
class CLPoints:
    """The step in OpenCL, in `ctx` (the device's own, or one sharing the GL context's objects)."""

    def __init__(self, device, ctx, queue, pos: np.ndarray, vel: np.ndarray):
        import pyopencl as cl

        self.cl, self.queue, self.n = cl, queue, len(pos)
        if ctx is device.ctx:  # the device's build cache keeps one kernel object a program
            self.kernel = device.build("interop/points.cl", {}).kernel("fall")
        else:
            self.kernel = cl.Program(ctx, kernelsrc.read("interop/points.cl")).build().fall
        flags = cl.mem_flags
        self.pos = cl.Buffer(ctx, flags.READ_WRITE | flags.COPY_HOST_PTR, hostbuf=pos)
        self.vel = cl.Buffer(ctx, flags.READ_WRITE | flags.COPY_HOST_PTR, hostbuf=vel)
        self.local = 64
        self.global_size = -(-self.n // self.local) * self.local

    def step(self):
        return self.kernel(self.queue, (self.global_size,), (self.local,), self.pos, self.vel, np.uint32(self.n),
                           np.float32(DT), np.float32(GRAVITY), np.float32(RESTITUTION))

    def read(self, out: np.ndarray) -> np.ndarray:
        self.cl.enqueue_copy(self.queue, out, self.pos, is_blocking=True)
        return out


class WarpPoints:
    def __init__(self, device, pos: np.ndarray, vel: np.ndarray):
        wp = device.wp
        kernels = kernelsrc.warp_module("interop/points_warp.py")
        self.device, self.wp, self.n = device, wp, len(pos)
        self.pos = wp.array(pos, dtype=wp.vec4, device=device.dev)
        self.vel = wp.array(vel, dtype=wp.vec4, device=device.dev)
        self.command = device.launch(kernels.fall, self.n, [self.pos, self.vel, DT, GRAVITY, RESTITUTION],
                                     block_dim=256)

    def step(self) -> None:
        self.command.launch()

    def read(self, out: np.ndarray) -> np.ndarray:
        return staged.warp_to_host(self.pos, out)  # (n, 4) float32 seen as n wp.vec4


# ---- the hand-offs into the vertex buffer -----------------------------------------------------
def staged_cl(sim: CLPoints, gl, vbo) -> Callable[[], None]:
    stage = np.empty((sim.n, 4), np.float32)

    def handoff() -> None:
        sim.read(stage)
        gl.make_current()
        staged.host_to_gl(stage, vbo)
        gl.synchronize()
    return handoff


def staged_warp(sim: WarpPoints, gl, vbo) -> Callable[[], None]:
    device = sim.device
    pinned = None if not device.is_cuda else device.wp.empty(sim.pos.shape, dtype=device.wp.vec4, device="cpu",
                                                             pinned=True)

    def handoff() -> None:
        if pinned is None:
            device.synchronize()  # the step may still be writing the array the VBO is filled from
            host = sim.pos.numpy()
        else:
            device.wp.copy(pinned, sim.pos)
            device.synchronize()
            host = pinned.numpy()
        gl.make_current()
        staged.host_to_gl(host, vbo)
        gl.synchronize()
    return handoff


def registered_warp(sim: WarpPoints, gl, vbo) -> Callable[[], None]:
    reason = gl_cuda.unavailable(sim.device.dev, gl.info.name)
    if reason:
        raise Skip(reason)
    gl.make_current()
    target = gl_cuda.RegisteredBuffer(vbo, sim.device.dev, write_discard=True)

    def handoff() -> None:
        gl.make_current()
        gl_cuda.warp_to_gl(sim.pos, target)
    return handoff


def sharing_cl(sim: CLPoints, shared: gl_cl.SharedContext, gl, vbo) -> Callable[[], None]:
    wrapped = shared.wrap(vbo)
    nbytes = 16 * sim.n

    def handoff() -> None:
        gl.make_current()
        gl.synchronize()  # the previous frame's draw has read the buffer
        shared.copy(wrapped, sim.pos, wrapped, nbytes)
        shared.queue.finish()
    return handoff


# ---- the cell ---------------------------------------------------------------------------------
class Pipeline:
    def __init__(self, cell: Cell, device, inputs):
        p, backend = cell.p, device.info.backend
        strategy = p["strategy"]
        if strategy not in OWN_STRATEGY[backend]:
            raise Skip(WHY_NOT[strategy])
        if strategy == "sharing":
            reason = gl_cl.device_reason(device.dev)
            if reason:
                raise Skip(reason)
        pos, vel = inputs["particles"]
        self.n, self.side = len(pos), p["frame"]
        self.gl = gl = peers.gl_device(device)
        gl.check_storage(pos.nbytes, "vertex buffer")
        self.vbo = gl.empty((self.n, 4), np.float32)
        gl.fill(self.vbo, np.nan, 4 * self.n)  # poisoned: a hand-off that writes nothing fails
        self.frame = frames.PointFrame(gl.ctx, self.vbo, self.side, self.side)
        self.sim, self.handoff, self.queue = self._simulation(device, strategy, pos, vel)
        self.device = device

    def _simulation(self, device, strategy: str, pos, vel) -> tuple[Any, Callable[[], None], Any]:
        gl = self.gl
        if device.info.backend == "warp":
            sim = WarpPoints(device, pos, vel)
            return sim, (registered_warp if strategy == "registered" else staged_warp)(sim, gl, self.vbo), None
        if strategy == "sharing":
            gl.make_current()
            try:
                shared = gl_cl.SharedContext(device.dev)
            except RuntimeError as exc:
                raise Skip(str(exc)) from None
            sim = CLPoints(device, shared.ctx, shared.queue, pos, vel)
            return sim, sharing_cl(sim, shared, gl, self.vbo), shared.queue
        sim = CLPoints(device, device.ctx, device.queue, pos, vel)
        return sim, staged_cl(sim, gl, self.vbo), device.queue

    def render(self) -> np.ndarray:
        self.gl.make_current()
        self.frame.draw(self.n)
        return self.frame.read()

    def run_for(self, stage: str) -> Callable[[], Any]:
        if stage == "step":
            return self.sim.step
        if stage == "handoff":
            return self.handoff
        if stage == "render":
            return self.render

        def whole_frame() -> None:
            self.sim.step()
            self.handoff()
            self.render()
        return whole_frame

    def outputs(self) -> dict[str, np.ndarray]:
        self.handoff()  # the vertex buffer holds the state the frame is drawn from
        positions = self.sim.read(np.empty((self.n, 4), np.float32))
        vbo = self.gl.download(self.vbo, (self.n, 4), np.float32)
        pixels = np.ascontiguousarray(self.render())
        with tempfile.TemporaryDirectory(prefix="gpgpu-interop-") as folder:
            path = Path(folder) / "frame.png"
            files.write_pixels(path, pixels)
            written = files.read_pixels(path, np.uint8)
        return {"positions": positions, "vbo": vbo, "frame": written}


def pipeline_launch(cell: Cell, device, inputs) -> Launch:
    if files.missing():  # each frame's check reads its PNG back
        raise Skip(f"the pipeline writes its frames as PNGs: {files.missing()}")
    pipe = Pipeline(cell, device, inputs)
    run = pipe.run_for(cell.p["stage"])
    if pipe.queue is not None and cell.p["stage"] != "step":
        run = opencl_bracket(pipe.queue)(run)  # OpenCL's timer spans the GL work between markers
    nbytes = 16 * pipe.n
    return Launch(run=run, outputs=pipe.outputs, own_traffic=Traffic(nbytes, nbytes, kind="copy"),
                  launch_shape={"particles": pipe.n, "frame": [pipe.side, pipe.side], "strategy": cell.p["strategy"],
                                "stage": cell.p["stage"], "gl": pipe.gl.info.name})
