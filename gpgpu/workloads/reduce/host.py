"""Host-side pieces every reduce implementation shares: the host-memory rule, the end-to-end
step, and the result shape of the library baselines."""

from __future__ import annotations

from typing import Any, Callable

import numpy as np

from gpgpu.errors import Skip
from gpgpu.workloads.reduce import IDENTITY
from gpgpu.workloads.reduce.geometry import Plan
from gpgpu.workloads.spec import Cell, Launch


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


def kernel_launch(device, cell: Cell, pl: Plan, x, y, out, run: Callable[[], Any],
                  occupancy: dict, **shape: Any) -> Launch:
    """The Launch every kernel implementation of reduce returns: one float result in `out`.
    A plan without a second pass accumulates into `out`, so it gets an untimed identity reset;
    `shape` adds to (or overrides) the plan's launch shape."""
    identity = IDENTITY[cell.p["op"]]
    reset = (lambda: device.fill(out, identity, 1)) if pl.partials == 0 else None
    return Launch(
        run=run,
        outputs=lambda: {"result": device.download(out, (1,), np.float32)},
        reset=reset,
        end_to_end=end_to_end(device, x, y, out, reset, run),
        own_traffic=pl.own_traffic,
        occupancy=occupancy,
        launch_shape={**pl.launch_shape(), **shape},
    )


def as_result(value) -> dict[str, np.ndarray]:
    return {"result": np.asarray(value, dtype=np.float32).reshape(1)}
