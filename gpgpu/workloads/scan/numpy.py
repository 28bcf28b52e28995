"""scan baseline: numpy.cumsum (a serial running sum in the input's dtype), made exclusive."""

from __future__ import annotations

import numpy as np

from gpgpu.workloads.spec import Cell, Launch


def setup(cell: Cell, device, inputs: dict) -> Launch:
    x = inputs["x"]
    out = np.empty_like(x)

    def run():
        out[0] = 0
        np.cumsum(x[:-1], dtype=x.dtype, out=out[1:])

    return Launch(run=run, outputs=lambda: {"out": out.copy()},
                  launch_shape={"call": "np.cumsum(x[:-1], out=out[1:])"},
                  check_context={"serial_chain": cell.p["n"]})


IMPLEMENTATIONS = {"library": setup}
