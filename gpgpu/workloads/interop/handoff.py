"""A buffer hand-off as a Launch: a path object moves the data (`forward`, `back`), and this
module runs it in the cell's direction, brackets it for the cell's timer, and reads what arrived.

A path has
    forward()            the source API's buffer -> the destination API's
    back()               the destination's -> a second buffer of the source API
    place_destination()  put the input in the destination by its own API (untimed; direction=back)
    arrived() -> dict    'forward' / 'back': what each leg delivered, as host arrays (untimed)
    sharing() -> dict    optional: 'same_pointer' / 'mutation_seen' per leg (DLPack and its twins)
Each leg finishes its work on the side that is not the cell's device before it returns (a GL
read-back, a glFinish, a Warp synchronize), so the device's timer, which brackets `run`, covers it.
"""

from __future__ import annotations

from typing import Any, Callable

import numpy as np

from gpgpu.workloads.interop import legs
from gpgpu.workloads.spec import Cell, Launch, Traffic


def buffer_launch(cell: Cell, path, bracket: Callable[[Callable[[], Any]], Callable[[], Any]] | None = None,
                  shape: dict | None = None, zero_copy: bool = False) -> Launch:
    """The Launch of one buffer path in the cell's direction; `bracket` wraps `run` for a timer
    that needs events (OpenCL's markers)."""
    direction = cell.p["direction"]
    if direction == "back":
        path.place_destination()
    steps = {"forward": [path.forward], "back": [path.back], "both": [path.forward, path.back]}[direction]

    def run() -> None:
        for step in steps:
            step()

    def outputs() -> dict[str, np.ndarray]:
        arrived = path.arrived()
        wanted = {"forward": ("forward",), "back": ("back",), "both": ("forward", "back")}[direction]
        out = {leg: arrived[leg] for leg in wanted}
        if hasattr(path, "sharing"):
            out.update(path.sharing(wanted))
        return out

    nbytes = 4 * cell.p["n"] * legs(direction)
    return Launch(run=bracket(run) if bracket else run, outputs=outputs,
                  own_traffic=Traffic(0, 0, kind="copy") if zero_copy else Traffic(nbytes, nbytes, kind="copy"),
                  launch_shape={"path": cell.variant, "direction": direction, **(shape or {})})


def opencl_bracket(queue) -> Callable[[Callable[[], Any]], Callable[[], list]]:
    """OpenCL's timer reads the events `run` returns: markers enqueued before and after the
    hand-off span all of it, the host-side legs included (the queue is idle in between)."""
    import pyopencl as cl

    def wrap(run: Callable[[], Any]) -> Callable[[], list]:
        def bracketed() -> list:
            start = cl.enqueue_marker(queue)
            run()
            return [start, cl.enqueue_marker(queue)]
        return bracketed
    return wrap
