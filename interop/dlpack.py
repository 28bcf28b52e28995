"""Warp <-> JAX, NumPy and CuPy by DLPack: the consumer gets a view of the producer's memory, no
copy, on whatever device it lives (host memory for warp:cpu, the GPU for warp:cuda:N).

The proof that nothing was copied is twofold (`shares_memory`): both arrays report the same data
pointer, and a value written through one side is read back through the other. JAX arrays are
immutable to JAX, so the write always goes through the Warp (or NumPy / CuPy) side.
"""

from __future__ import annotations

from typing import Any, Callable

import numpy as np

from interop.pointers import data_pointer

# the DLPack consumer of each peer: which arrays it can take, and why it cannot take the others
HOST_ONLY = {"numpy": "NumPy imports host-memory DLPack tensors only (kDLCPU)"}
CUDA_ONLY = {"cupy": "CuPy arrays live in CUDA memory: a host (warp:cpu) tensor is not theirs to import"}


def unavailable(peer: str, warp_is_cuda: bool) -> str | None:
    """Why a DLPack hand-off between a Warp array and `peer` cannot be zero-copy here (None: it can)."""
    if warp_is_cuda and peer in HOST_ONLY:
        return HOST_ONLY[peer]
    if not warp_is_cuda and peer in CUDA_ONLY:
        return CUDA_ONLY[peer]
    return None


def warp_to_jax(array) -> Any:
    import warp as wp

    return wp.to_jax(array)


def jax_to_warp(array) -> Any:
    import warp as wp

    return wp.from_jax(array)


def warp_to_numpy(array) -> np.ndarray:
    return np.from_dlpack(array)


def numpy_to_warp(array: np.ndarray) -> Any:
    import warp as wp

    return wp.from_dlpack(array)


def warp_to_cupy(array) -> Any:
    import cupy

    return cupy.from_dlpack(array)


def cupy_to_warp(array) -> Any:
    import warp as wp

    return wp.from_dlpack(array)


TO_PEER: dict[str, Callable[[Any], Any]] = {"jax": warp_to_jax, "numpy": warp_to_numpy, "cupy": warp_to_cupy}
FROM_PEER: dict[str, Callable[[Any], Any]] = {"jax": jax_to_warp, "numpy": numpy_to_warp, "cupy": cupy_to_warp}


# ---- reading and writing one element, per API (the mutation probe) ---------------------------
def read_element(array, index: int) -> np.float32:
    """One element as float32, through the array's own API."""
    if hasattr(array, "fill_"):  # wp.array: a one-element slice copied to the host
        return np.float32(array[index:index + 1].numpy()[0])
    element = array[index]
    if hasattr(element, "get"):  # cupy: no implicit conversion to NumPy, .get() copies to the host
        element = element.get()
    return np.float32(np.asarray(element))  # numpy, jax (a device computation)


def write_element(array, index: int, value: float) -> None:
    """Write one element through a mutable API (Warp, NumPy, CuPy); JAX arrays are immutable."""
    if hasattr(array, "fill_"):
        array[index:index + 1].fill_(float(value))
    else:
        array[index] = value


def mutation_seen(written, read, index: int = 0) -> bool:
    """Write a value unlike the current one through `written`, read it through `read`, then put
    the old value back: True when the other side saw the write (they share memory). `index` must
    hold a finite value (its float32 restores exactly)."""
    old = read_element(written, index)
    sentinel = np.float32(-1.5 if old != -1.5 else 2.5)
    write_element(written, index, sentinel)
    try:
        return bool(read_element(read, index) == sentinel)
    finally:
        write_element(written, index, old)


def shares_memory(a, b, writable=None, index: int = 0) -> tuple[bool, bool]:
    """(same data pointer, a write through `writable` (default a) seen through the other)."""
    writable = a if writable is None else writable
    other = b if writable is a else a
    return data_pointer(a) == data_pointer(b), mutation_seen(writable, other, index)
