"""reduce baseline: NumPy's own float32 reductions (np.sum is pairwise, np.dot is BLAS sdot)."""

from __future__ import annotations

import numpy as np

from gpgpu.workloads.reduce.host import as_result
from gpgpu.workloads.spec import Cell, Launch

CALLS = {"sum": np.sum, "min": np.min, "max": np.max}


def setup(cell: Cell, device, inputs: dict) -> Launch:
    op, x = cell.p["op"], inputs["x"]
    y = inputs.get("y")
    box: dict = {}

    def run():
        box["value"] = np.dot(x, y) if op == "dot" else CALLS[op](x)

    # np.sum adds in blocks of 128 with 8 accumulators before its pairwise tree; BLAS sdot's
    # order is the library's own, so its chain is bounded by n.
    chain = 128 if op == "sum" else cell.p["n"]
    return Launch(run=run, outputs=lambda: as_result(box["value"]),
                  launch_shape={"call": f"np.{op}"}, check_context={"serial_chain": chain})


IMPLEMENTATIONS = {"library": setup}
