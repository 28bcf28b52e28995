"""Host-side pieces every reduce implementation shares: the end-to-end step, the Launch of a
kernel, and the result shape of the library baselines."""

from __future__ import annotations

from typing import Any, Callable

import numpy as np

from gpgpu.workloads.reduce import IDENTITY
from gpgpu.workloads.reduce.geometry import Plan
from gpgpu.workloads.spec import Cell, Launch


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
                  occupancy: dict, serial_chain: int | None = None, **shape: Any) -> Launch:
    """The Launch every kernel implementation of reduce returns: one float result in `out`.
    A plan without a second pass accumulates into `out`, so it gets an untimed identity reset;
    `shape` adds to the plan's launch shape; `serial_chain` overrides the plan's chain (the sum
    check's bound) where the backend adds combines of its own."""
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
        check_context={"serial_chain": pl.serial_chain if serial_chain is None else serial_chain},
    )


def as_result(value) -> dict[str, np.ndarray]:
    return {"result": np.asarray(value, dtype=np.float32).reshape(1)}
