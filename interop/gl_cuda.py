"""GL buffer <-> Warp CUDA array through wp.RegisteredGLBuffer: the buffer is registered with CUDA
once, then mapped for each frame (a Warp array over the GL buffer's own device memory), used, and
unmapped before GL touches it again. Mapping orders itself after the GL work already issued, so
a compute shader's writes are seen without a glFinish.

`fallback_to_copy=False` always: Warp would otherwise fall back silently to a copy through the
host (through pyglet), which is the staged path passing for the registered one.
"""

from __future__ import annotations

import re
from contextlib import contextmanager
from typing import Any, Iterator

SOFTWARE_GL = re.compile(r"llvmpipe|softpipe|swrast", re.I)


def unavailable(warp_device, gl_renderer: str) -> str | None:
    """Why a buffer of a GL context on `gl_renderer` cannot be registered with `warp_device`."""
    if not warp_device.is_cuda:
        return (f"wp.RegisteredGLBuffer maps a GL buffer into CUDA memory: warp:{warp_device.alias} "
                "has no CUDA context")
    if SOFTWARE_GL.search(gl_renderer):
        return (f"GL runs on {gl_renderer.strip()}, in host memory: CUDA registers buffers of a GL context "
                f"on its own GPU only ({warp_device.alias})")
    return None


class RegisteredBuffer:
    """One GL buffer (a moderngl Buffer) registered with a Warp CUDA device. The GL context that
    owns the buffer must be current when it is made, mapped and unmapped."""

    def __init__(self, gl_buffer, warp_device, read_only: bool = False, write_discard: bool = False):
        import warp as wp

        flags = wp.RegisteredGLBuffer.NONE
        if read_only:
            flags = wp.RegisteredGLBuffer.READ_ONLY
        elif write_discard:
            flags = wp.RegisteredGLBuffer.WRITE_DISCARD
        self.gl_buffer = gl_buffer
        self.registered = wp.RegisteredGLBuffer(gl_buffer.glo, device=warp_device, flags=flags,
                                                fallback_to_copy=False)

    @contextmanager
    def mapped(self, dtype, shape) -> Iterator[Any]:
        """A Warp array over the buffer for the block; unmapped at its end (GL may use it again)."""
        array = self.registered.map(dtype=dtype, shape=shape)
        try:
            yield array
        finally:
            self.registered.unmap()


def gl_to_warp(source: RegisteredBuffer, target) -> None:
    """Map the GL buffer, copy it device to device into `target` (a Warp array), unmap."""
    import warp as wp

    with source.mapped(target.dtype, target.shape) as view:
        wp.copy(target, view)


def warp_to_gl(source, target: RegisteredBuffer) -> None:
    """Map the GL buffer, copy the Warp array into it device to device, unmap."""
    import warp as wp

    with target.mapped(source.dtype, source.shape) as view:
        wp.copy(view, source)
