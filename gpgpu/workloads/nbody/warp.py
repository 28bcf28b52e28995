"""nbody in NVIDIA Warp (kernels/nbody/nbody_warp.py), on the launch geometry every language shares.

naive is a SIMT kernel; the tiled variants use Warp's tile API (wp.tile_load into shared memory).
Warp runs a CPU kernel on one thread (effective block_dim 1): there a block is one thread that
stages the tile alone, and local_size only sets the tile (the harness runs the first value swept)."""

from __future__ import annotations

import math

import numpy as np

from gpgpu.backends import kernelsrc, occupancy
from gpgpu.workloads.nbody import DT, EPS2
from gpgpu.workloads.nbody.geometry import check_launch, plan
from gpgpu.workloads.spec import Cell, Launch

KERNELS = "nbody/nbody_warp.py"


class Stepper:
    def __init__(self, cell: Cell, device, inputs: dict):
        import warp as wp

        self.wp, self.device, self.pl = wp, device, plan(cell)
        pl, info = self.pl, device.info
        kernels = kernelsrc.warp_module(KERNELS)
        self.block_dim = device.effective_block_dim(pl.local_size)
        self.shared = 16 * pl.tile  # the staged tile (an estimate: Warp reports none)
        if info.kind != "cpu":
            check_launch(pl, info.max_work_group_size, info.local_mem_bytes, "Warp's CUDA block limit")
        n = pl.n
        self.x = [device.empty((n, 4), np.float32) for _ in range(2)]
        self.v = [device.empty((n, 4), np.float32) for _ in range(2)]
        self.vx = [device.view(a.reshape((4 * n,)), wp.vec4) for a in self.x]
        self.vv = [device.view(a.reshape((4 * n,)), wp.vec4) for a in self.v]
        self.upload(inputs["x"], inputs["v"])
        for array in (self.x[1], self.v[1]):
            array.fill_(float("nan"))  # poisoned: a body nobody writes fails the check
        if pl.tile == 0:
            self.kernel = kernels.naive_kernel(EPS2, DT, pl.rsqrt)
            self.dim, self.tiled = [n], False
            self.groups = math.ceil(n / self.block_dim)
        else:
            self.kernel = kernels.tiled_kernel(EPS2, DT, pl.rsqrt, pl.tile, self.block_dim, pl.bodies, pl.unroll)
            self.groups = math.ceil(n / (self.block_dim * pl.bodies))
            self.dim, self.tiled = [self.groups], True
        self.commands = [device.launch(self.kernel, self.dim, [self.vx[s], self.vv[s], self.vx[1 - s],
                                                               self.vv[1 - s], n],
                                       block_dim=self.block_dim, tiled=self.tiled) for s in (0, 1)]
        device.synchronize()

    def upload(self, x: np.ndarray, v: np.ndarray, pair: int = 0) -> None:
        self.device.fill(self.x[pair], np.ascontiguousarray(x, np.float32))
        self.device.fill(self.v[pair], np.ascontiguousarray(v, np.float32))

    def step(self, src: int = 0) -> None:
        self.commands[src].launch()

    def read(self, pair: int) -> tuple[np.ndarray, np.ndarray]:
        shape = (self.pl.n, 4)
        return (self.device.download(self.x[pair], shape, np.float32),
                self.device.download(self.v[pair], shape, np.float32))

    def close(self) -> None:
        self.commands, self.x, self.v, self.vx, self.vv = [], [], [], [], []


def stepper(cell: Cell, device, inputs: dict) -> Stepper:
    return Stepper(cell, device, inputs)


def setup(cell: Cell, device, inputs: dict) -> Launch:
    st = Stepper(cell, device, inputs)
    pl = st.pl

    def outputs() -> dict[str, np.ndarray]:
        x, v = st.read(1)
        return {"x": x, "v": v}

    def end_to_end() -> None:
        st.upload(inputs["x"], inputs["v"])
        st.step(0)
        st.read(1)

    return Launch(
        run=lambda: st.step(0),
        outputs=outputs,
        end_to_end=end_to_end,
        own_traffic=pl.own_traffic,
        occupancy=occupancy.describe(device.info, pl.local_size, None, st.shared, block_dim=st.block_dim,
                                     shared_bytes_source="estimate"),
        launch_shape={**pl.launch_shape(), "block_dim": st.block_dim, "groups": st.groups,
                      "api": "wp.launch_tiled + wp.tile_load" if st.tiled else "wp.launch (SIMT)"},
        check_context={"serial_chain": pl.serial_chain},
    )


IMPLEMENTATIONS = {"naive": setup, "tiled-local": setup, "tiled-unrolled": setup}
