"""nbody baseline: vectorised NumPy all-pairs in float32 (the precision of the kernels), chunked
over i so memory stays bounded: for a block of rows, the (rows, n) arrays of r, d2 and
w = m / (d2 sqrt d2) in preallocated buffers, then a = sum_j w r by einsum, then the step. The block
is sized to about 2^16 pairs (256 KiB per array: the L2), the fastest measured on the 2-core
development VM (0.45 G interactions/s at n = 4096, against 0.24 with 2^20-pair blocks)."""

from __future__ import annotations

import numpy as np

from gpgpu.workloads.nbody import DT, EPS2
from gpgpu.workloads.spec import Cell, Launch

PAIRS_PER_BLOCK = 1 << 16


class AllPairs:
    """Preallocated buffers for one n; step(x, v, x_out, v_out) writes the new state."""

    def __init__(self, n: int, xp=np, pairs: int = PAIRS_PER_BLOCK):
        self.xp, self.n = xp, n
        self.rows = max(1, min(n, pairs // max(n, 1)))
        shape = (self.rows, n)
        self.r = [xp.empty(shape, xp.float32) for _ in range(3)]
        self.d2, self.tmp = xp.empty(shape, xp.float32), xp.empty(shape, xp.float32)
        self.a = xp.empty((n, 3), xp.float32)

    def accelerations(self, x) -> object:
        xp, n, eps2 = self.xp, self.n, np.float32(EPS2)
        cols = [xp.ascontiguousarray(x[:, k]) for k in range(3)]  # strided columns slow every pass
        mass = xp.ascontiguousarray(x[:, 3])[None, :]
        for start in range(0, n, self.rows):
            stop = min(start + self.rows, n)
            rows = stop - start
            r = [buf[:rows] for buf in self.r]
            d2, w = self.d2[:rows], self.tmp[:rows]
            for k in range(3):
                xp.subtract(cols[k][None, :], cols[k][start:stop, None], out=r[k])
            xp.multiply(r[0], r[0], out=d2)
            for k in (1, 2):
                xp.multiply(r[k], r[k], out=w)
                d2 += w
            d2 += eps2
            xp.sqrt(d2, out=w)
            w *= d2
            xp.divide(mass, w, out=w)  # m_j / d2^1.5 = m_j inv^3
            for k in range(3):
                self.a[start:stop, k] = xp.einsum("ij,ij->i", w, r[k])
        return self.a

    def step(self, x, v, x_out, v_out) -> None:
        a, dt = self.accelerations(x), np.float32(DT)
        v_out[:] = v
        v_out[:, :3] += a * dt
        x_out[:] = x
        x_out[:, :3] += v_out[:, :3] * dt


def setup(cell: Cell, device, inputs: dict) -> Launch:
    x, v = inputs["x"], inputs["v"]
    solver = AllPairs(cell.p["n"])
    x_out, v_out = np.full_like(x, np.nan), np.full_like(v, np.nan)
    return Launch(run=lambda: solver.step(x, v, x_out, v_out),
                  outputs=lambda: {"x": x_out.copy(), "v": v_out.copy()},
                  launch_shape={"call": "numpy float32 broadcasting + einsum, rows of i per block",
                                "rows_per_block": solver.rows, "interactions": cell.p["n"] ** 2},
                  check_context={"serial_chain": cell.p["n"]})


IMPLEMENTATIONS = {"library": setup}
