"""The staged twin of every hand-off: the data copied out to host memory by the producer's API
and copied in by the consumer's. Each function moves one array; where the host copy itself is the
consumer's memory (warp:cpu, a NumPy array) there is one copy, not two.

GL buffers are moderngl Buffers, OpenCL buffers pyopencl Buffers with their queue, Warp arrays
wp.arrays on any device, JAX arrays on any device."""

from __future__ import annotations

from typing import Any

import numpy as np


# ---- GL (moderngl) ----------------------------------------------------------------------------
def gl_to_host(buffer, out: np.ndarray) -> np.ndarray:
    """glGetBufferSubData into `out` (any writable host array, a Warp CPU array's view included)."""
    buffer.read_into(out, size=out.nbytes)
    return out


def host_to_gl(host: np.ndarray, buffer) -> None:
    """glBufferSubData from host memory."""
    buffer.write(np.ascontiguousarray(host))


# ---- OpenCL (pyopencl) ------------------------------------------------------------------------
def cl_to_host(queue, buffer, out: np.ndarray):
    """A blocking enqueue_copy device -> host; returns its event."""
    import pyopencl as cl

    return cl.enqueue_copy(queue, out, buffer, is_blocking=True)


def host_to_cl(queue, host: np.ndarray, buffer, blocking: bool = True):
    import pyopencl as cl

    return cl.enqueue_copy(queue, buffer, np.ascontiguousarray(host), is_blocking=blocking)


# ---- Warp -------------------------------------------------------------------------------------
def host_view(array) -> np.ndarray | None:
    """The host memory of a warp:cpu array (None on CUDA): staging into it is the one copy."""
    return array.numpy() if array.device.is_cpu else None


def warp_to_host(array, out: np.ndarray) -> np.ndarray:
    """Device -> host: into `out`, through a non-owning wp.array over it (no temporary)."""
    import warp as wp

    wp.copy(wp.array(out, dtype=array.dtype, device="cpu", copy=False), array)
    wp.synchronize_device(array.device)
    return out


def host_to_warp(host: np.ndarray, array) -> None:
    """Host -> device, synchronized (the host array may be reused at once)."""
    import warp as wp

    wp.copy(array, wp.array(np.ascontiguousarray(host), dtype=array.dtype, device="cpu", copy=False))
    wp.synchronize_device(array.device)


def pinned_like(array) -> np.ndarray:
    """A page-locked host array of `array`'s shape on CUDA (DMA at full speed); plain memory on the CPU."""
    import warp as wp

    if array.device.is_cpu:
        return np.empty(array.shape, wp.dtype_to_numpy(array.dtype))
    return wp.empty(array.shape, dtype=array.dtype, device="cpu", pinned=True).numpy()


# ---- JAX, NumPy, CuPy -------------------------------------------------------------------------
def jax_from_host(host: np.ndarray, device) -> Any:
    """A JAX array holding a copy of `host`. On the CPU jax.device_put aliases a 64-byte-aligned
    NumPy array instead of copying it (a Warp CPU array's memory is aligned): the copy is made
    here, and JAX keeps that copy as its own."""
    import jax

    return jax.device_put(np.array(host, copy=True), device).block_until_ready()


def jax_to_host(array) -> np.ndarray:
    """np.asarray of a JAX array: a view on the CPU, a device -> host copy on a GPU."""
    return np.asarray(array)


def warp_copy_of(host: np.ndarray, device) -> Any:
    """A new Warp array on `device` holding a copy of `host`."""
    import warp as wp

    out = wp.array(np.ascontiguousarray(host), device=device, copy=True)
    wp.synchronize_device(device)
    return out


def cupy_from_host(host: np.ndarray) -> Any:
    import cupy

    return cupy.asarray(host)


def cupy_to_host(array) -> np.ndarray:
    return array.get()
