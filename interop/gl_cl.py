"""GL buffer <-> OpenCL buffer through cl_khr_gl_sharing: an OpenCL context made for the GL
context (CL_GL_CONTEXT_KHR with CL_EGL_DISPLAY_KHR: these contexts are EGL's), the GL buffer
wrapped once (clCreateFromGLBuffer), then acquired, used and released for each frame. Without
cl_khr_gl_event the GL work must be finished (glFinish) before the acquire.

Where sharing is not offered the reason says which link is missing: the device's extension
(PoCL lists none), pyopencl's GL support (cl.have_gl()), or an OpenCL platform that takes GLX
contexts only (NVIDIA's, with an EGL context)."""

from __future__ import annotations

import ctypes
from typing import Any

EXTENSION = "cl_khr_gl_sharing"


def device_reason(cl_device) -> str | None:
    """Why this OpenCL device cannot share GL objects at all (None: it lists the extension)."""
    if EXTENSION not in cl_device.extensions.split():
        return f"{cl_device.platform.name.strip()} ({cl_device.name.strip()}) does not offer {EXTENSION}"
    import pyopencl as cl

    if not cl.have_gl():
        return f"pyopencl {cl.VERSION_TEXT} was built without GL interop (cl.have_gl() is False)"
    return None


def current_egl() -> tuple[int, int]:
    """(EGLDisplay, EGLContext) current on this thread: what CL_EGL_DISPLAY_KHR and CL_GL_CONTEXT_KHR take."""
    egl = ctypes.CDLL("libEGL.so.1")
    egl.eglGetCurrentDisplay.restype = ctypes.c_void_p
    egl.eglGetCurrentContext.restype = ctypes.c_void_p
    return int(egl.eglGetCurrentDisplay() or 0), int(egl.eglGetCurrentContext() or 0)


class SharedContext:
    """An OpenCL context and profiling queue sharing objects with the current (EGL) GL context.
    Raises RuntimeError with the platform's refusal where it will not share with EGL."""

    def __init__(self, cl_device):
        import pyopencl as cl

        reason = device_reason(cl_device)
        if reason:
            raise RuntimeError(reason)
        display, context = current_egl()
        props = cl.context_properties
        if not hasattr(props, "EGL_DISPLAY_KHR"):
            raise RuntimeError(f"pyopencl {cl.VERSION_TEXT} has no CL_EGL_DISPLAY_KHR: it shares with GLX only")
        try:
            self.ctx = cl.Context(properties=[(props.PLATFORM, cl_device.platform), (props.GL_CONTEXT_KHR, context),
                                              (props.EGL_DISPLAY_KHR, display)], devices=[cl_device])
        except cl.Error as exc:
            raise RuntimeError(f"{cl_device.platform.name.strip()} refuses to share with an EGL GL context "
                               f"({exc})") from None
        self.cl = cl
        self.queue = cl.CommandQueue(self.ctx, cl_device,
                                     properties=cl.command_queue_properties.PROFILING_ENABLE)

    def wrap(self, gl_buffer) -> Any:
        """clCreateFromGLBuffer over a moderngl Buffer."""
        return self.cl.GLBuffer(self.ctx, self.cl.mem_flags.READ_WRITE, gl_buffer.glo)

    def copy(self, target, source, shared, nbytes: int) -> list:
        """Acquire `shared` (a wrapped GL buffer), copy `source` -> `target` on the device, release;
        returns the events in order. The caller has finished its GL work (glFinish)."""
        cl, q = self.cl, self.queue
        events = [cl.enqueue_acquire_gl_objects(q, [shared])]
        events.append(cl.enqueue_copy(q, target, source, byte_count=nbytes))
        events.append(cl.enqueue_release_gl_objects(q, [shared]))
        return events
