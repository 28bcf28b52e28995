"""Host-side pieces every reduce implementation shares: the host-memory rule, the end-to-end
step, and the result shape of the library baselines."""

from __future__ import annotations

from typing import Any, Callable

import numpy as np

from gpgpu.errors import Skip
from gpgpu.workloads.spec import Cell


def require_host_memory(cell: Cell, device) -> None:
    """A strategy the device lacks is a skip carrying the device's reason."""
    strategy = cell.p["host_memory"]
    reason = device.info.host_memory.get(strategy)
    if reason:
        raise Skip(f"host_memory={strategy}: {reason}")


def end_to_end(device, x, y, out, reset: Callable[[], None] | None,
               run: Callable[[], Any]) -> Callable[[], None]:
    """Upload the inputs by their strategy, reset, run, download the result."""

    def step() -> None:
        x.upload()
        if y is not x:
            y.upload()
        if reset:
            reset()
        run()
        device.download(out, (1,), np.float32)

    return step


def as_result(value) -> dict[str, np.ndarray]:
    return {"result": np.asarray(value, dtype=np.float32).reshape(1)}
