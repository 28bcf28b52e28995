"""particles in GLSL compute (kernels/particles/particles.comp): the passes of particles.cl, one
shader per entry, on the plan every language shares. The step's constants travel in a uniform
block (binding 0); a memory barrier separates passes that read what the one before wrote."""

from __future__ import annotations

from typing import Any

import numpy as np

from gpgpu.backends import occupancy
from gpgpu.workloads.common import require_local_size
from gpgpu.workloads.shared import uniform_grid_glsl as uniform_grid
from gpgpu.workloads.shared.stepping import step_launch
from gpgpu.workloads.particles.geometry import (
    NEIGHBOUR_CELLS,
    SCAN_ITEMS,
    SCAN_LOCAL,
    Plan,
    cell_list_bytes,
    max_candidates,
    own_traffic,
    pack_state,
    param_block,
    plan,
    require_fits,
    stored_shape,
    unpack_state,
)
from gpgpu.workloads.spec import Cell, Launch

KERNEL_FILE = "particles/particles.comp"
VARIANTS = ("brute-force", "atomic-cells", "sorted-grid")
INVOCATIONS = "GL_MAX_COMPUTE_WORK_GROUP_INVOCATIONS"


# ---- one step ---------------------------------------------------------------------------------
class Stepper:
    def __init__(self, device, pl: Plan, x: np.ndarray | None = None, loop_margin: int = 1):
        """`x` (positions) sizes the grid gathers' loops against llvmpipe's loop limit; a
        simulation asks for `loop_margin` times what its initial state needs."""
        info = device.info
        self.device, self.pl = device, pl
        ls = pl.local_size
        require_local_size(ls, info.max_work_group_size, INVOCATIONS)
        require_local_size(ls, info.max_work_item_sizes[0], "GL_MAX_COMPUTE_WORK_GROUP_SIZE.x")
        device.grid(pl.groups)  # a dispatch the device cannot take is a skip, here
        self._check_loops(x, loop_margin)
        base = {"SOA": int(pl.soa), "LOCAL_SIZE": ls, "SCAN_LOCAL": SCAN_LOCAL, "SCAN_ITEMS": SCAN_ITEMS}

        def shader(entry: str, shared: int = 0, **extra):
            return device.build(KERNEL_FILE, {**base, entry: 1, **extra}, shared)

        self.shared = 32 * ls if pl.variant == "brute-force" else 0
        # through the device (it makes its context current): the block binds as a uniform buffer
        self.params = device.input_buffer(param_block(pl.model, pl.capacity, pl.write_counts), "copy").arg
        n = max(pl.n, 1)
        self.counts = device.empty((n,), np.uint32)
        self.overflow = None
        if pl.variant == "brute-force":
            self.collide = shader("KERNEL_BRUTE", self.shared)
        elif pl.variant == "atomic-cells":
            require_fits(cell_list_bytes(pl), info.max_alloc_bytes, f"capacity={pl.capacity} cell lists")
            self.bin = shader("KERNEL_BIN")
            self.collide = shader("KERNEL_CELLS")
            self.count = device.empty((pl.model.cells,), np.uint32)
            self.items = device.empty((pl.model.cells * pl.capacity,), np.uint32)
            self.overflow = device.empty((1,), np.uint32)
        else:
            require_local_size(SCAN_LOCAL, info.max_work_group_size, INVOCATIONS + " (the counting sort's scan)")
            self.grid = uniform_grid.grid_buffers(device, pl.n, pl.model.cells, shader)
            self.collide = shader("KERNEL_SORTED", REORDERED=int(pl.reorder))
            if pl.reorder:
                self.reorder = shader("KERNEL_REORDER")
                self.sorted = self.state()
        self.report = device.kernel_report(self.collide)

    def _check_loops(self, x: np.ndarray | None, margin: int) -> None:
        """llvmpipe ends every loop after 65535 iterations, nested loops counted together."""
        pl, dev = self.pl, self.device
        if not dev.info.features.get("loop_limit"):
            return
        if pl.variant == "brute-force":
            dev.require_loop(pl.n + pl.groups, "brute-force's loop over every particle")
        elif pl.variant == "atomic-cells":
            dev.require_loop(NEIGHBOUR_CELLS * (1 + pl.capacity), "atomic-cells' walk of 27 cell lists")
        elif x is not None and len(x):
            most, candidates = max_candidates(x, pl.model)
            dev.require_loop(margin * candidates + NEIGHBOUR_CELLS, "sorted-grid's walk of its 27 cells")
            dev.require_loop(margin * most, "the counting sort's rank within a cell")

    def bind_params(self) -> None:
        make_current = getattr(self.device, "make_current", None)
        if make_current is not None:
            make_current()
        self.params.bind_to_uniform_block(0)

    def state(self) -> tuple[Any, Any]:
        shape = stored_shape(max(self.pl.n, 1), self.pl.soa)
        return self.device.empty(shape, np.float32), self.device.empty(shape, np.float32)

    def upload(self, x: np.ndarray, v: np.ndarray) -> tuple[Any, Any]:
        return tuple(self.device.input_buffer(pack_state(a, self.pl.soa), "copy").arg for a in (x, v))

    def poison(self, pair) -> None:
        words = 3 * self.pl.n if self.pl.soa else 4 * self.pl.n
        for buffer in pair:
            self.device.fill(buffer, np.nan, max(words, 1))

    def enqueue(self, src, dst) -> None:
        """One step from src = (pos, vel) into dst."""
        pl, dev = self.pl, self.device
        (pos, vel), (pos_out, vel_out) = src, dst
        out = {2: pos_out, 3: vel_out, 4: self.counts}
        if pl.variant == "brute-force":
            self.bind_params()
            self.collide.dispatch(pl.groups, {0: pos, 1: vel, **out})
        elif pl.variant == "atomic-cells":
            dev.fill_uint(self.count, 0, pl.model.cells)
            dev.fill_uint(self.overflow, 0, 1)
            self.bind_params()
            self.bin.dispatch(pl.groups, {0: pos, 5: self.count, 6: self.items, 7: self.overflow})
            dev.barrier()
            self.collide.dispatch(pl.groups, {0: pos, 1: vel, **out, 5: self.count, 6: self.items})
        else:
            uniform_grid.build_sorted_grid(dev, pl.groups, self.bind_params, pos, self.grid)
            grid = {5: self.grid.cell_start, 6: self.grid.order}
            self.bind_params()
            if pl.reorder:
                spos, svel = self.sorted
                self.reorder.dispatch(pl.groups, {0: pos, 1: vel, 2: spos, 3: svel, 6: self.grid.order})
                dev.barrier()
                self.collide.dispatch(pl.groups, {0: spos, 1: svel, **out, **grid})
            else:
                self.collide.dispatch(pl.groups, {0: pos, 1: vel, **out, **grid})
        dev.barrier()

    def read(self, pair) -> dict[str, np.ndarray]:
        n, soa, dev = self.pl.n, self.pl.soa, self.device
        shape = stored_shape(max(n, 1), soa)
        out = {"x": unpack_state(dev.download(pair[0], shape, np.float32), n, soa),
               "v": unpack_state(dev.download(pair[1], shape, np.float32), n, soa),
               "overflow": dev.download(self.overflow, (1,), np.uint32) if self.overflow is not None
               else np.zeros(1, np.uint32)}
        if self.pl.write_counts:
            out["counts"] = dev.download(self.counts, (max(n, 1),), np.uint32)[:n]
        return out

    def grid_arrays(self) -> dict[str, np.ndarray]:
        return uniform_grid.download(self.device, self.grid, self.pl.n)


def make_stepper(device, pl: Plan, x: np.ndarray | None = None, loop_margin: int = 1) -> Stepper:
    return Stepper(device, pl, x, loop_margin)


def setup(cell: Cell, device, inputs: dict) -> Launch:
    pl = plan(cell)
    st = Stepper(device, pl, inputs["x"])
    report = {k: v for k, v in st.report.items() if k != "shared_bytes"}
    return step_launch(device, st, inputs, own_traffic(pl),
                       occupancy.describe(device.info, pl.local_size, None, st.shared, **report),
                       {**pl.launch_shape(), "dispatch": list(device.grid(pl.groups))})


IMPLEMENTATIONS = {name: setup for name in VARIANTS}
UNSUPPORTED = {"warp-example": "Warp's example_dem runs on the warp backend only"}
