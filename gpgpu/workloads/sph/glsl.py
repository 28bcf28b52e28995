"""sph in GLSL compute (kernels/sph/sph.comp, which includes the shared grid build): the passes of
sph.cl, one shader per entry, on the plan every language shares. The step's constants travel in
a uniform block (binding 0); a memory barrier separates passes that read what the one before wrote."""

from __future__ import annotations

from typing import Any

import numpy as np

from gpgpu.backends import occupancy
from gpgpu.workloads import shared
from gpgpu.workloads.common import require_local_size
from gpgpu.workloads.shared import uniform_grid_glsl as uniform_grid
from gpgpu.workloads.shared.stepping import step_launch
from gpgpu.workloads.spec import Cell, Launch
from gpgpu.workloads.sph.geometry import (RADIX_BITS, RADIX_ITEMS, Plan, max_candidates, own_traffic, pack,
                                          param_block, plan, radix_chunks, radix_passes, require_fits)

KERNEL_FILE = "sph/sph.comp"
VARIANTS = ("brute-force", "grid-counting", "grid-radix", "atomic-buckets")
INVOCATIONS = "GL_MAX_COMPUTE_WORK_GROUP_INVOCATIONS"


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
        base = {"LOCAL_SIZE": ls, **shared.scan_defines()}

        def shader(entry: str, shared_bytes: int = 0, **extra):
            return device.build(KERNEL_FILE, {**base, entry: 1, **extra}, shared_bytes)

        self.shared = 32 * ls if pl.variant == "brute-force" else 0
        self.params = device.input_buffer(param_block(pl.model, pl.capacity, pl.write_counts), "copy").arg
        n = max(pl.n, 1)
        self.xr = device.empty((n, 4), np.float32)
        self.counts = device.empty((n,), np.uint32)
        self.overflow = None
        if pl.variant == "brute-force":
            self.density = shader("KERNEL_DENSITY_BRUTE", 16 * ls)
            self.force = shader("KERNEL_FORCE_BRUTE", self.shared)
        elif pl.variant == "atomic-buckets":
            require_fits(4 * pl.model.cells * pl.capacity, info.max_alloc_bytes, f"capacity={pl.capacity} buckets")
            self.bin = shader("KERNEL_BIN")
            self.density = shader("KERNEL_DENSITY_BUCKETS")
            self.force = shader("KERNEL_FORCE_BUCKETS")
            self.count = device.empty((pl.model.cells,), np.uint32)
            self.items = device.empty((pl.model.cells * pl.capacity,), np.uint32)
            self.overflow = device.empty((1,), np.uint32)
        else:
            require_local_size(shared.SCAN_LOCAL, info.max_work_group_size, INVOCATIONS + " (the sort's scan)")
            if pl.variant == "grid-radix":
                self.radix = RadixBuild(device, pl, shader)
            else:
                self.grid = uniform_grid.grid_buffers(device, pl.n, pl.model.cells, shader)
            self.density = shader("KERNEL_DENSITY_ROWS", REORDERED=int(pl.reorder))
            self.force = shader("KERNEL_FORCE_ROWS", REORDERED=int(pl.reorder))
            if pl.reorder:
                self.reorder = shader("KERNEL_REORDER")
                self.sorted = self.state()
        self.report = device.kernel_report(self.force)

    def _check_loops(self, x: np.ndarray | None, margin: int) -> None:
        """llvmpipe ends every loop after 65535 iterations, nested loops counted together."""
        pl, dev, m = self.pl, self.device, self.pl.model
        if not dev.info.features.get("loop_limit"):
            return
        if pl.variant == "brute-force":
            dev.require_loop(pl.n + pl.groups, "brute-force's loop over every particle")
        elif pl.variant == "atomic-buckets":
            dev.require_loop(m.searched * (1 + pl.capacity), f"atomic-buckets' walk of {m.searched} buckets")
        elif x is not None and len(x):
            most, candidates = max_candidates(x, m)
            spans = (2 * m.reach + 1) ** (2 if m.cell_order == "row-major" else 3)  # contiguous runs of cells
            dev.require_loop(margin * candidates + spans, f"the grid gather's walk of its {m.searched} cells")
            dev.require_loop(margin * most, "the counting sort's rank within a cell")

    def bind_params(self) -> None:
        make_current = getattr(self.device, "make_current", None)
        if make_current is not None:
            make_current()
        self.params.bind_to_uniform_block(0)

    def state(self) -> tuple[Any, Any]:
        n = max(self.pl.n, 1)
        return self.device.empty((n, 4), np.float32), self.device.empty((n, 4), np.float32)

    def upload(self, x: np.ndarray, v: np.ndarray) -> tuple[Any, Any]:
        return tuple(self.device.input_buffer(pack(a), "copy").arg for a in (x, v))

    def poison(self, pair) -> None:
        for buffer in pair:
            self.device.fill(buffer, np.nan, 4 * max(self.pl.n, 1))

    def enqueue(self, src, dst) -> None:
        """One step from src = (pos, vel) into dst."""
        pl, dev = self.pl, self.device
        (pos, vel), (pos_out, vel_out) = src, dst
        out = {2: pos_out, 3: vel_out}
        if pl.variant == "brute-force":
            self.bind_params()
            self.density.dispatch(pl.groups, {0: pos, 4: self.xr, 5: self.counts})
            dev.barrier()
            self.force.dispatch(pl.groups, {1: vel, 4: self.xr, **out})
        elif pl.variant == "atomic-buckets":
            dev.fill_uint(self.count, 0, pl.model.cells)
            dev.fill_uint(self.overflow, 0, 1)
            self.bind_params()
            buckets = {6: self.count, 7: self.items}
            self.bin.dispatch(pl.groups, {0: pos, 5: self.overflow, **buckets})
            dev.barrier()
            self.density.dispatch(pl.groups, {0: pos, 4: self.xr, 5: self.counts, **buckets})
            dev.barrier()
            self.force.dispatch(pl.groups, {1: vel, 4: self.xr, **out, **buckets})
        else:
            if pl.variant == "grid-radix":
                order, start = self.radix.enqueue(self, pos)
            else:
                uniform_grid.build_sorted_grid(dev, pl.groups, self.bind_params, pos, self.grid)
                order, start = self.grid.order, self.grid.cell_start
            grid = {6: start, 7: order}
            self.bind_params()
            if pl.reorder:
                spos, svel = self.sorted
                self.reorder.dispatch(pl.groups, {0: pos, 1: vel, 2: spos, 3: svel, 7: order})
                dev.barrier()
                pos, vel = spos, svel
            self.density.dispatch(pl.groups, {0: pos, 4: self.xr, 5: self.counts, **grid})
            dev.barrier()
            self.force.dispatch(pl.groups, {1: vel, 4: self.xr, **out, **grid})
        dev.barrier()

    def read(self, pair) -> dict[str, np.ndarray]:
        n, dev = self.pl.n, self.device
        shape = (max(n, 1), 4)
        xo, vo = dev.download(pair[0], shape, np.float32)[:n], dev.download(pair[1], shape, np.float32)[:n]
        out = {"x": xo[:, :3].copy(), "v": vo[:, :3].copy(), "rho": xo[:, 3].copy(),
               "overflow": dev.download(self.overflow, (1,), np.uint32) if self.overflow is not None
               else np.zeros(1, np.uint32)}
        if self.pl.write_counts:
            out["counts"] = dev.download(self.counts, (max(n, 1),), np.uint32)[:n]
        return out

    def grid_arrays(self) -> dict[str, np.ndarray]:
        if self.pl.variant == "grid-radix":
            return self.radix.download(self.device)
        return uniform_grid.download(self.device, self.grid, self.pl.n)


class RadixBuild:
    """grid-radix's build: sph.cl's LSD radix sort of (cell id, index) pairs, RADIX_BITS per pass
    (per-chunk digit counts, the shared scan, a stable in-order scatter per chunk), then cell_start
    by a binary search per cell. order / cell_start mean what the counting sort's do."""

    ENTRIES = ("keys", "count", "scatter", "cell_start")

    def __init__(self, device, pl: Plan, shader):
        n, cells = max(pl.n, 1), pl.model.cells
        device.check_storage(4 * (cells + 1), "grid-radix's cell offsets")
        self.n, self.cells = pl.n, cells
        self.chunks, self.passes = radix_chunks(pl.n), radix_passes(cells)
        self.keys = [device.empty((n,), np.uint32) for _ in range(2)]
        self.values = [device.empty((n,), np.uint32) for _ in range(2)]
        size = (1 << RADIX_BITS) * self.chunks
        self.hist, self.offsets = device.empty((size,), np.uint32), device.empty((size,), np.uint32)
        self.scan = uniform_grid.scan_buffers(device, size)
        self.cell_start = device.empty((cells + 1,), np.uint32)
        self.order = self.values[self.passes % 2]  # where the last pass leaves the indices
        digits = {"RADIX_BITS": RADIX_BITS, "RADIX_ITEMS": RADIX_ITEMS}
        self.shaders = {name: shader(f"KERNEL_RADIX_{name.upper()}", **digits) for name in self.ENTRIES}
        self.shaders.update(uniform_grid.scan_shaders(shader))

    def enqueue(self, st: Stepper, pos) -> tuple[Any, Any]:
        """Dispatch the build from positions `pos`; returns (order, cell_start)."""
        dev, s, ls = st.device, self.shaders, st.pl.local_size
        chunk_groups = -(-self.chunks // ls)
        st.bind_params()
        s["keys"].dispatch(st.pl.groups, {0: pos, 4: self.keys[0], 5: self.values[0]})
        dev.barrier()
        levels, ins, outs, sink = self.scan
        for p in range(self.passes):
            src, dst, shift = p % 2, (p + 1) % 2, RADIX_BITS * p
            st.bind_params()
            s["count"].dispatch(chunk_groups, {4: self.keys[src], 5: self.hist}, shift=shift, chunks=self.chunks)
            dev.barrier()
            uniform_grid.exclusive_scan(dev, s, levels, [self.hist, *ins], [self.offsets, *outs], sink)
            st.bind_params()
            s["scatter"].dispatch(chunk_groups, {4: self.keys[src], 5: self.values[src], 6: self.offsets,
                                                 2: self.keys[dst], 3: self.values[dst]},
                                  shift=shift, chunks=self.chunks)
            dev.barrier()
        st.bind_params()
        s["cell_start"].dispatch(-(-(self.cells + 1) // ls), {4: self.keys[self.passes % 2], 6: self.cell_start},
                                 cells=self.cells)
        dev.barrier()
        return self.order, self.cell_start

    def download(self, device) -> dict[str, np.ndarray]:
        return {"order": device.download(self.order, (max(self.n, 1),), np.uint32)[:self.n],
                "cell_start": device.download(self.cell_start, (self.cells + 1,), np.uint32)}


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
UNSUPPORTED = {"warp-example": "Warp's example_sph runs on the warp backend only"}
