"""What the library baselines (numpy, jax, cupy) share: the host-memory rule and the result shape."""

from __future__ import annotations

import numpy as np

from gpgpu.errors import Skip
from gpgpu.workloads.spec import Cell


def require_copy(cell: Cell, device) -> None:
    reason = device.info.host_memory.get(cell.p["host_memory"])
    if reason:
        raise Skip(f"host_memory={cell.p['host_memory']}: {reason}")


def as_result(value) -> dict[str, np.ndarray]:
    return {"result": np.asarray(value, dtype=np.float32).reshape(1)}
