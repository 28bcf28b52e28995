"""memspace baselines: NumPy's per-chunk float32 sums of x (a read stream), and of x[perm] (a
gather by fancy indexing, into a temporary). One chunk of items_per_thread values per sum, the
sums a contiguous work-item of the kernels writes; the last chunk is zero-padded once, untimed,
so the timed call is one reduction over a (chunks, items) view."""

from __future__ import annotations

import numpy as np

from gpgpu.workloads.memspace import geometry
from gpgpu.workloads.spec import Cell, Launch


def setup(cell: Cell, device, inputs: dict) -> Launch:
    items, chunks = cell.p["items_per_thread"], geometry.outputs(cell)
    gather = cell.variant == "library-gather"
    # a whole number of chunks: x zero-padded (and perm pointing the padding at a zero) once, here
    x = np.zeros(chunks * items + int(gather), np.float32)
    x[: inputs["x"].size] = inputs["x"]
    perm = np.full(chunks * items, x.size - 1, np.intp) if gather else None  # intp: no cast per call
    if gather:
        perm[: inputs["perm"].size] = inputs["perm"]
    box: dict = {}

    def run() -> None:
        values = x[perm] if gather else x[: chunks * items]
        box["sums"] = values.reshape(chunks, items).sum(axis=1)

    call = "x[perm].reshape(chunks, items).sum(axis=1)" if gather else "x.reshape(chunks, items).sum(axis=1)"
    return Launch(run=run, outputs=lambda: {"sums": box["sums"]}, own_traffic=geometry.own_traffic(cell),
                  launch_shape={"call": call, "chunks": chunks, "items_per_thread": items})


IMPLEMENTATIONS = {"library": setup, "library-gather": setup}
