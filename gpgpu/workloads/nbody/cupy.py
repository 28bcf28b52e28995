"""nbody peer baseline on CUDA: the NumPy all-pairs step (numpy.py's AllPairs: broadcasting and
einsum over blocks of rows, float32) run by CuPy, with 2^24 pairs a block (64 MiB a buffer)."""

from __future__ import annotations

from gpgpu.workloads.nbody.numpy import AllPairs
from gpgpu.workloads.spec import Cell, Launch

PAIRS_PER_BLOCK = 1 << 24


def setup(cell: Cell, device, inputs: dict) -> Launch:
    cp, n = device.cupy, cell.p["n"]
    with cp.cuda.Device(device.index):
        x, v = cp.asarray(inputs["x"]), cp.asarray(inputs["v"])
        x_out, v_out = cp.full_like(x, cp.nan), cp.full_like(v, cp.nan)
        solver = AllPairs(n, xp=cp, pairs=PAIRS_PER_BLOCK)

    def run():
        with cp.cuda.Device(device.index):
            solver.step(x, v, x_out, v_out)

    def end_to_end():
        with cp.cuda.Device(device.index):
            fresh_x, fresh_v = cp.asarray(inputs["x"]), cp.asarray(inputs["v"])
            solver.step(fresh_x, fresh_v, x_out, v_out)
            cp.asnumpy(x_out), cp.asnumpy(v_out)

    return Launch(run=run, outputs=lambda: {"x": cp.asnumpy(x_out), "v": cp.asnumpy(v_out)}, end_to_end=end_to_end,
                  launch_shape={"call": "cupy float32 broadcasting + einsum, rows of i per block",
                                "rows_per_block": solver.rows, "interactions": n * n},
                  check_context={"serial_chain": n})


IMPLEMENTATIONS = {"library": setup}
