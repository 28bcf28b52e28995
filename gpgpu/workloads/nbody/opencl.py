"""nbody in OpenCL C (kernels/nbody/nbody.cl), on the launch geometry every language shares.

A Stepper holds the built kernel and two pairs of buffers; step(src) reads pair src and writes the
other (the harness times step(0) again and again, a simulation alternates)."""

from __future__ import annotations

import numpy as np

from gpgpu.backends import occupancy
from gpgpu.errors import Skip
from gpgpu.workloads.nbody.geometry import check_launch, defines, plan
from gpgpu.workloads.spec import Cell, Launch

KERNEL_FILE = "nbody/nbody.cl"


class Stepper:
    def __init__(self, cell: Cell, device, inputs: dict):
        info = device.info
        self.device, self.pl = device, plan(cell)
        pl = self.pl
        self.shared = check_launch(pl, info.max_work_group_size, info.local_mem_bytes,
                                   "the device's max work-group size")
        built = device.build(KERNEL_FILE, defines(pl))
        self.name = "nbody_naive" if pl.tile == 0 else "nbody_tiled"
        self.kernel = built.kernel(self.name)
        self.report = device.kernel_report(built, self.name)
        if self.report["max_work_group_size"] < pl.local_size:
            raise Skip(f"local_size={pl.local_size} exceeds this kernel's limit ({self.report['max_work_group_size']})")
        shape = (pl.n, 4)
        self.x = [device.empty(shape, np.float32) for _ in range(2)]
        self.v = [device.empty(shape, np.float32) for _ in range(2)]
        self.upload(inputs["x"], inputs["v"])
        for buffer in (self.x[1], self.v[1]):
            device.fill(buffer, np.nan, 4 * pl.n)  # poisoned: a body nobody writes fails the check
        device.synchronize()

    def upload(self, x: np.ndarray, v: np.ndarray, pair: int = 0) -> None:
        cl, q = self.device.cl, self.device.queue
        cl.enqueue_copy(q, self.x[pair], np.ascontiguousarray(x, np.float32), is_blocking=True)
        cl.enqueue_copy(q, self.v[pair], np.ascontiguousarray(v, np.float32), is_blocking=True)

    def step(self, src: int = 0):
        """Enqueue one step from pair src into the other; returns the event."""
        pl, dst = self.pl, 1 - src
        return self.kernel(self.device.queue, (pl.work_items,), (pl.local_size,), self.x[src], self.v[src],
                           self.x[dst], self.v[dst], np.uint32(pl.n))

    def read(self, pair: int) -> tuple[np.ndarray, np.ndarray]:
        shape = (self.pl.n, 4)
        return (self.device.download(self.x[pair], shape, np.float32),
                self.device.download(self.v[pair], shape, np.float32))

    def close(self) -> None:
        for buffer in (*self.x, *self.v):
            buffer.release()
        self.x, self.v = [], []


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

    reported = {k: v for k, v in st.report.items() if k not in ("registers", "local_mem_bytes")}
    return Launch(
        run=lambda: st.step(0),
        outputs=outputs,
        end_to_end=end_to_end,
        own_traffic=pl.own_traffic,
        occupancy=occupancy.describe(device.info, pl.local_size, st.report.get("registers"), st.shared, **reported),
        launch_shape={**pl.launch_shape(), "kernel": st.name},
        check_context={"serial_chain": pl.serial_chain},
    )


IMPLEMENTATIONS = {"naive": setup, "tiled-local": setup, "tiled-unrolled": setup}
