"""nbody in GLSL compute (kernels/nbody/nbody.comp), on the launch geometry every language shares.

Mesa's llvmpipe ends every shader loop after 65535 trips (nested loops counted together), silently:
there the gather is split into j-chunks (geometry.j_chunks), each one dispatch, the partial
accelerations carried between them in float32 through a buffer (the same additions in the same
order as one pass), the last chunk integrating. Elsewhere one dispatch gathers every body."""

from __future__ import annotations

import numpy as np

from gpgpu.backends import occupancy
from gpgpu.errors import Skip
from gpgpu.workloads.common import require_local_size
from gpgpu.workloads.nbody.geometry import check_launch, defines, j_chunks, loop_iterations, plan
from gpgpu.workloads.spec import Cell, Launch

KERNEL_FILE = "nbody/nbody.comp"
GLSL_WIDTHS = (1, 2, 4)
ACCUMULATE, LAST = 1, 2  # chunk_flags


class Stepper:
    def __init__(self, cell: Cell, device, inputs: dict):
        info = device.info
        self.device, self.pl = device, plan(cell)
        pl = self.pl
        if pl.bodies not in GLSL_WIDTHS:
            raise Skip(f"bodies_per_item={pl.bodies}: GLSL vectors have at most 4 components")
        self.shared = check_launch(pl, info.max_work_group_size, info.local_mem_bytes,
                                   "GL_MAX_COMPUTE_WORK_GROUP_INVOCATIONS")
        require_local_size(pl.local_size, info.max_work_item_sizes[0], "GL_MAX_COMPUTE_WORK_GROUP_SIZE.x")
        self.chunks = j_chunks(pl, info.features.get("loop_limit"))
        longest = max(end - begin for begin, end in self.chunks)
        device.require_loop(loop_iterations(pl, longest), "one dispatch's gather")  # a guard: chunks fit
        self.grid = device.grid(pl.groups)  # a launch the device cannot take is a skip, here
        self.program = device.build(KERNEL_FILE, defines(pl, suffix=""), self.shared)
        n = pl.n
        device.check_storage(16 * n, "a body buffer")
        self.x = [device.empty((n, 4), np.float32) for _ in range(2)]
        self.v = [device.empty((n, 4), np.float32) for _ in range(2)]
        # partial sums between chunks (a placeholder where one dispatch gathers everything)
        self.acc = device.empty((n if len(self.chunks) > 1 else 1, 4), np.float32)
        self.upload(inputs["x"], inputs["v"])
        for buffer in (self.x[1], self.v[1]):
            device.fill(buffer, np.nan, 4 * n)  # poisoned: a body nobody writes fails the check
        device.synchronize()

    def upload(self, x: np.ndarray, v: np.ndarray, pair: int = 0) -> None:
        self.device.barrier()
        self.x[pair].write(np.ascontiguousarray(x, np.float32))
        self.v[pair].write(np.ascontiguousarray(v, np.float32))

    def step(self, src: int = 0) -> None:
        pl, dst, last = self.pl, 1 - src, len(self.chunks) - 1
        buffers = {0: self.x[src], 1: self.v[src], 2: self.x[dst], 3: self.v[dst], 4: self.acc}
        for k, (begin, end) in enumerate(self.chunks):
            flags = (ACCUMULATE if k else 0) | (LAST if k == last else 0)
            self.program.dispatch(pl.groups, buffers, n=pl.n, j_begin=begin, j_end=end, chunk_flags=flags)
            self.device.barrier()  # the next chunk reads the partial sums, the next step the bodies

    def read(self, pair: int) -> tuple[np.ndarray, np.ndarray]:
        shape = (self.pl.n, 4)
        return (self.device.download(self.x[pair], shape, np.float32),
                self.device.download(self.v[pair], shape, np.float32))

    def close(self) -> None:
        for buffer in (*self.x, *self.v, self.acc):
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

    report = device.kernel_report(st.program)
    return Launch(
        run=lambda: st.step(0),
        outputs=outputs,
        end_to_end=end_to_end,
        own_traffic=pl.own_traffic,
        occupancy=occupancy.describe(device.info, pl.local_size, None, st.shared,
                                     **{k: v for k, v in report.items() if k != "shared_bytes"}),
        launch_shape={**pl.launch_shape(), "dispatch": list(st.grid), "j_chunks": len(st.chunks)},
        check_context={"serial_chain": pl.serial_chain},
    )


IMPLEMENTATIONS = {"naive": setup, "tiled-local": setup, "tiled-unrolled": setup}
