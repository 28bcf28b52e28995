"""The backend contract, written down: what a workload implementation may call on a device.

Two kinds of device exist. A *baseline* device (numpy, jax, cupy, opencv, scipy) only describes
itself and times a call. A *kernel* device (opencl, glsl, warp) also builds kernels and owns
buffers. tests/test_backend_contract.py checks every device present against these protocols and
their promises (a build error carries its log, builds are cached, a host strategy the device lacks
is a Skip carrying the device's reason, fill then download gives the value back, the timer is
positive). Anything a workload calls beyond this is backend-specific and says so where it is used
(e.g. GLSLDevice.grid, WarpDevice.launch).
"""

from __future__ import annotations

from typing import Any, Callable, Mapping, Protocol, runtime_checkable

import numpy as np

from gpgpu.backends.base import DeviceInfo


@runtime_checkable
class HostInput(Protocol):
    """A read-only kernel input placed by one host-memory strategy."""

    arg: Any  # what the kernel takes (a buffer, an image, an array)

    def upload(self) -> None:
        """Move the host data to where the kernel reads it (the per-iteration host cost)."""


@runtime_checkable
class BaselineDevice(Protocol):
    info: DeviceInfo

    def time(self, run: Callable[[], Any]) -> float:
        """Seconds one call of `run` took by `info.timer`; `run` only enqueues where it can."""

    def synchronize(self) -> None:
        """Return once everything enqueued has finished."""

    def close(self) -> None:
        """Release the context (idempotent)."""


@runtime_checkable
class KernelDevice(BaselineDevice, Protocol):
    def build(self, kernel: Any, defines: Mapping[str, object], **hints: Any) -> Any:
        """Compile `kernel` (a path under kernels/, or a Warp kernel object) with `defines`;
        cached by source, defines and device; raises KernelBuildError with the compiler log,
        the options and the source path. `hints` are backend-specific (GLSL's shared_bytes,
        Warp's block_dim)."""

    def kernel_report(self, built: Any, name: str | None = None) -> dict[str, Any]:
        """What the API reports about one compiled kernel (occupancy inputs); always has
        "kernel", the name it was reported under."""

    def input_buffer(self, host: np.ndarray, strategy: str) -> HostInput:
        """`host` placed by a host-memory strategy; raises Skip with the device's reason for a
        strategy it lacks (DeviceInfo.host_memory)."""

    def empty(self, shape: Any, dtype: Any) -> Any:
        """An uninitialised device buffer of that shape and dtype."""

    def fill(self, buffer: Any, value: float, count: int) -> Any:
        """Set the first `count` float32 values on the device (resets and NaN poisoning)."""

    def download(self, buffer: Any, shape: Any, dtype: Any, out: np.ndarray | None = None) -> np.ndarray:
        """A host copy of the buffer's contents: a fresh array, or `out` filled (a host array
        reused across downloads spares gigabyte page faults)."""
