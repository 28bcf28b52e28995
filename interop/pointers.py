"""Where an array keeps its data, for every API the hand-offs touch: two arrays that report the
same address share memory (the proof that a DLPack hand-off copied nothing)."""

from __future__ import annotations

from typing import Any


def data_pointer(array: Any) -> int:
    """The address of the first element: Warp (`ptr`), JAX (`unsafe_buffer_pointer`), CuPy
    (`data.ptr`), NumPy and anything with `__array_interface__`."""
    if hasattr(array, "ptr") and isinstance(getattr(array, "ptr"), int):  # wp.array
        return int(array.ptr)
    if hasattr(array, "unsafe_buffer_pointer"):  # jax.Array
        return int(array.unsafe_buffer_pointer())
    if hasattr(array, "data") and hasattr(array.data, "ptr"):  # cupy.ndarray
        return int(array.data.ptr)
    if hasattr(array, "__array_interface__"):  # numpy.ndarray
        return int(array.__array_interface__["data"][0])
    raise TypeError(f"no data pointer known for {type(array).__name__}")
