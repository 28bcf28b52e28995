"""sort in GLSL compute (kernels/sort/sort.comp): the passes of sort.cl, one shader per entry, a
buffer barrier between dispatches.

`GridBuilder` is the host side other workloads reuse:

    builder = GridBuilder(device, n, grid, variant="radix", local_size=64, items_per_thread=16,
                          radix_bits=6)
    order, cell_start = builder.enqueue(positions)   # moderngl Buffers: n uint32, grid^3 + 1 uint32

positions is a buffer of n vec4 (std430: 16 bytes each); the grid is the box [-1, 1)^3 cut into
grid^3 cells. On a device with a loop limit (llvmpipe ends every shader loop after 65535
iterations, nested ones counted together) the counting fix-up's loops depend on how crowded the
cells are: pass `cell_counts` (particles per cell, e.g. from the previous step) to check them, or
the builder checks the worst case (every particle in one cell) and skips with the reason.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from gpgpu.backends import occupancy
from gpgpu.workloads.sort import ORIGIN, cell_ids, inv_cell
from gpgpu.workloads.sort.geometry import (
    Plan,
    check_launch,
    defines,
    fixup_loop_bound,
    own_traffic,
    plan,
    worst_fixup_loop_bound,
)
from gpgpu.workloads.spec import Cell, Launch

KERNEL_FILE = "sort/sort.comp"
ADD_GROUP = 256  # work-group of the element-wise add_offsets pass


class Scan:
    """The multi-level exclusive scan of `size` uint32 values (sort.comp's scan_blocks / add_offsets)."""

    def __init__(self, device, shader, size: int, block: int, shared: int):
        self.device, self.block = device, block
        self.scan_blocks = shader("KERNEL_SCAN_BLOCKS", shared_bytes=shared)
        self.add_offsets = shader("KERNEL_ADD_OFFSETS", local_size=ADD_GROUP)
        self.levels = [size]
        while self.levels[-1] > block:
            self.levels.append(-(-self.levels[-1] // block))
        self.ins = [None] + [device.empty((s,), np.uint32) for s in self.levels[1:]]
        self.outs = [None] + [device.empty((s,), np.uint32) for s in self.levels[1:]]
        self.sink = device.empty((1,), np.uint32)

    def dispatch(self, x, out) -> None:
        d = self.device
        ins, outs = [x, *self.ins[1:]], [out, *self.outs[1:]]
        for level, size in enumerate(self.levels):
            sums = ins[level + 1] if level + 1 < len(ins) else self.sink
            self.scan_blocks.dispatch(-(-size // self.block), {0: ins[level], 1: outs[level], 2: sums}, n=size)
            d.barrier()
        for level in range(len(self.levels) - 2, -1, -1):
            size = self.levels[level]
            self.add_offsets.dispatch(-(-size // ADD_GROUP), {1: outs[level], 2: outs[level + 1]}, n=size)
            d.barrier()


class GridBuilder:
    """The grid build of sort/<variant> ("counting" or "radix") for n particles on a grid^3 grid."""

    def __init__(self, device, n: int, grid: int, variant: str = "radix", local_size: int = 64,
                 items_per_thread: int = 16, radix_bits: int = 6, cell_counts: np.ndarray | None = None):
        params = {"n": n, "grid": grid, "local_size": local_size, "items_per_thread": items_per_thread}
        if variant == "radix":
            params["radix_bits"] = radix_bits
        self.plan = pl = plan(Cell("sort", variant, device.info.slug, tuple(params.items())),
                              device.info.compute_units)
        self.device, info = device, device.info
        self.local_bytes = check_launch(pl, info.max_work_group_size, info.local_mem_bytes,
                                        "GL_MAX_COMPUTE_WORK_GROUP_INVOCATIONS")
        if variant == "counting":
            bound = (worst_fixup_loop_bound(pl, cooperative=True) if cell_counts is None
                     else fixup_loop_bound(pl, np.asarray(cell_counts), cooperative=True))
            what = ("sort/counting's fix-up (the longest cells' bitonic sort, "
                    + ("with these inputs' cell counts)" if cell_counts is not None else
                       "for unknown cell counts: every particle in one cell)"))
            device.require_loop(bound, what)
        self.base = defines(pl)
        for nbytes, what in ((16 * n, "the positions"), (4 * (pl.cells + 1), "cell_start")):
            device.check_storage(nbytes, what)
        self.uniforms = {"origin": float(np.float32(ORIGIN)), "inv_cell": float(inv_cell(grid)), "grid": grid}
        self.order = device.empty((n,), np.uint32)
        self.cell_start = device.empty((pl.cells + 1,), np.uint32)
        if variant == "radix":
            self._radix_buffers()
        else:
            self._counting_buffers()

    def shader(self, entry: str, local_size: int | None = None, shared_bytes: int = 0):
        return self.device.build(KERNEL_FILE, {**self.base, "LOCAL_SIZE": local_size or self.plan.local_size,
                                               entry: 1}, shared_bytes)

    # ---- counting ------------------------------------------------------------------------
    def _counting_buffers(self) -> None:
        d, pl = self.device, self.plan
        self.cell_histogram = self.shader("KERNEL_CELL_HISTOGRAM")
        self.counting_scatter = self.shader("KERNEL_COUNTING_SCATTER")
        self.sort_small_cells = self.shader("KERNEL_SORT_SMALL_CELLS")
        self.sort_big_cells = self.shader("KERNEL_SORT_BIG_CELLS")
        self.main_program = self.sort_big_cells
        self.cells, self.rank = d.empty((pl.n,), np.uint32), d.empty((pl.n,), np.uint32)
        self.count = d.empty((pl.cells + 1,), np.uint32)
        self.big_list, self.big_count = d.empty((max(pl.cells, 1),), np.uint32), d.empty((1,), np.uint32)
        self.scan = Scan(d, self.shader, pl.cells + 1, pl.block, self.local_bytes)

    def _dispatch_counting(self, positions) -> None:
        d, pl, ls = self.device, self.plan, self.plan.local_size
        groups = -(-pl.n // ls)
        d.fill_uint(self.count, 0, pl.cells + 1)
        d.fill_uint(self.big_count, 0, 1)
        self.cell_histogram.dispatch(groups, {0: positions, 1: self.cells, 2: self.rank, 3: self.count}, n=pl.n,
                                     **self.uniforms)
        d.barrier()
        self.scan.dispatch(self.count, self.cell_start)
        self.counting_scatter.dispatch(groups, {1: self.cells, 2: self.rank, 3: self.cell_start, 4: self.order},
                                       n=pl.n)
        d.barrier()
        lists = {3: self.cell_start, 4: self.order, 5: self.big_list, 6: self.big_count}
        self.sort_small_cells.dispatch(-(-pl.cells // ls), lists, cell_count=pl.cells)
        d.barrier()
        if pl.big_groups:
            self.sort_big_cells.dispatch(pl.big_groups, lists)
            d.barrier()

    # ---- radix ---------------------------------------------------------------------------
    def _radix_buffers(self) -> None:
        d, pl = self.device, self.plan
        self.cell_keys = self.shader("KERNEL_CELL_KEYS")
        self.radix_histogram = self.shader("KERNEL_RADIX_HISTOGRAM", shared_bytes=4 * pl.digits)
        self.radix_scatter = self.shader("KERNEL_RADIX_SCATTER", shared_bytes=self.local_bytes)
        self.cell_bounds = self.shader("KERNEL_CELL_BOUNDS")
        self.cell_counts = self.shader("KERNEL_CELL_COUNTS")
        self.main_program = self.radix_scatter
        self.keys = [d.empty((pl.n,), np.uint32), d.empty((pl.n,), np.uint32)]
        self.values = [d.empty((pl.n,), np.uint32), d.empty((pl.n,), np.uint32)]
        self.values[pl.passes % 2] = self.order  # the pair the last pass writes (the first when none)
        entries = pl.digits * pl.blocks
        self.hist, self.offsets = d.empty((entries,), np.uint32), d.empty((entries,), np.uint32)
        self.scan = Scan(d, self.shader, entries, pl.block, self.local_bytes)
        self.first, self.last = d.empty((pl.cells + 1,), np.uint32), d.empty((pl.cells + 1,), np.uint32)
        self.counts = d.empty((pl.cells + 1,), np.uint32)
        self.cell_scan = Scan(d, self.shader, pl.cells + 1, pl.block, self.local_bytes)

    def _dispatch_radix(self, positions) -> None:
        d, pl, ls = self.device, self.plan, self.plan.local_size
        self.cell_keys.dispatch(-(-pl.n // ls), {0: positions, 1: self.keys[0], 2: self.values[0]}, n=pl.n,
                                **self.uniforms)
        d.barrier()
        for p in range(pl.passes):
            src, dst, shift = p % 2, 1 - p % 2, p * pl.radix_bits
            self.radix_histogram.dispatch(pl.blocks, {1: self.keys[src], 7: self.hist}, n=pl.n, shift=shift,
                                          blocks=pl.blocks)
            d.barrier()
            self.scan.dispatch(self.hist, self.offsets)
            self.radix_scatter.dispatch(pl.blocks, {1: self.keys[src], 2: self.values[src], 3: self.keys[dst],
                                                    4: self.values[dst], 5: self.offsets},
                                        n=pl.n, shift=shift, blocks=pl.blocks)
            d.barrier()
        d.fill_uint(self.first, 0, pl.cells + 1)
        d.fill_uint(self.last, 0, pl.cells + 1)
        self.cell_bounds.dispatch(-(-(pl.n + 1) // ls), {1: self.keys[pl.passes % 2], 2: self.first, 3: self.last},
                                  n=pl.n)
        d.barrier()
        self.cell_counts.dispatch(-(-(pl.cells + 1) // ls), {2: self.first, 3: self.last, 4: self.counts},
                                  cell_count=pl.cells)
        d.barrier()
        self.cell_scan.dispatch(self.counts, self.cell_start)

    # ---- both ----------------------------------------------------------------------------
    def enqueue(self, positions) -> tuple[Any, Any]:
        """Dispatch the build on `positions` (n vec4); returns (order, cell_start) buffers, their
        writes made visible to what runs next (glMemoryBarrier)."""
        if self.plan.variant == "radix":
            self._dispatch_radix(positions)
        else:
            self._dispatch_counting(positions)
        return self.order, self.cell_start


def setup(cell: Cell, device, inputs: dict) -> Launch:
    info, host = device.info, inputs["positions"]
    p = cell.p
    counts = None
    if cell.variant == "counting" and info.features.get("loop_limit"):
        # how crowded these inputs' cells are decides the fix-up's loops (a host-side count, untimed)
        counts = np.bincount(cell_ids(host, p["grid"]), minlength=p["grid"] ** 3)
    builder = GridBuilder(device, p["n"], p["grid"], cell.variant, p["local_size"], p["items_per_thread"],
                          p.get("radix_bits", 6), cell_counts=counts)
    pl: Plan = builder.plan
    positions = device.input_buffer(host, p["host_memory"])
    device.fill_uint(builder.order, 0xFFFFFFFF, pl.n)  # poisoned
    device.fill_uint(builder.cell_start, 0xFFFFFFFF, pl.cells + 1)

    def run() -> None:
        builder.enqueue(positions.arg)

    def outputs() -> dict:
        return {"order": device.download(builder.order, (pl.n,), np.uint32),
                "cell_start": device.download(builder.cell_start, (pl.cells + 1,), np.uint32)}

    def end_to_end() -> None:
        positions.upload()
        run()
        outputs()

    report = device.kernel_report(builder.main_program)
    return Launch(run=run, outputs=outputs, end_to_end=end_to_end, own_traffic=own_traffic(pl),
                  occupancy=occupancy.describe(info, pl.local_size, None, builder.local_bytes,
                                               **{k: v for k, v in report.items() if k != "shared_bytes"}),
                  launch_shape={**pl.launch_shape(), "dispatch": list(device.grid(max(pl.blocks, 1)))})


IMPLEMENTATIONS = {"counting": setup, "radix": setup}
