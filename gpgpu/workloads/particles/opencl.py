"""particles in OpenCL C (kernels/particles/particles.cl), on the plan every language shares.

A Stepper builds the program, holds the parameter block and the grid's buffers, and enqueues one
step from a (position, velocity) pair of buffers into another: the benchmark's setup steps the
inputs into its outputs, the simulation ping-pongs two pairs."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from gpgpu.backends import occupancy
from gpgpu.errors import Skip
from gpgpu.workloads.common import require_local_size
from gpgpu.workloads.particles.geometry import (
    SCAN_BLOCK,
    SCAN_ITEMS,
    SCAN_LOCAL,
    Plan,
    cell_list_bytes,
    own_traffic,
    pack_state,
    param_block,
    plan,
    require_fits,
    stored_shape,
    unpack_state,
)
from gpgpu.workloads.spec import Cell, Launch

KERNEL_FILE = "particles/particles.cl"
COLLIDE = {"brute-force": "collide_brute", "atomic-cells": "collide_cells", "sorted-grid": "collide_sorted"}
MAX_WG = "the device's max work-group size"


def _rounded(n: int, local: int) -> int:
    return max(1, -(-n // local)) * local


# ---- the sorted grid's build ----------------------------------------------------------------
@dataclass
class GridBuffers:
    """What the sorted grid's build writes (order: n uint32, stable by cell id; cell_start: G^3 + 1
    uint32 offsets, cell_start[G^3] = n) and its scratch."""

    order: Any
    cell_start: Any
    count: Any  # G^3 + 1 counters (the last stays 0: its scanned value is n)
    cell_of: Any
    slot_of: Any
    unsorted: Any
    scan_in: list = field(default_factory=list)  # block sums of each upper scan level
    scan_out: list = field(default_factory=list)
    sink: Any = None


def grid_buffers(device, pl: Plan) -> GridBuffers:
    n, cells = max(pl.n, 1), pl.model.cells
    require_fits(4 * (cells + 1), device.info.max_alloc_bytes, "the grid's cell offsets")
    grid = GridBuffers(device.empty((n,), np.uint32), device.empty((cells + 1,), np.uint32),
                       device.empty((cells + 1,), np.uint32), device.empty((n,), np.uint32),
                       device.empty((n,), np.uint32), device.empty((n,), np.uint32))
    for size in pl.scan_levels[1:]:
        grid.scan_in.append(device.empty((size,), np.uint32))
        grid.scan_out.append(device.empty((size,), np.uint32))
    grid.sink = device.empty((1,), np.uint32)
    return grid


def build_sorted_grid(device, built, pl: Plan, params, pos, grid: GridBuffers) -> list:
    """Enqueue the uniform grid's build from positions `pos` (the plan's layout): grid.order and
    grid.cell_start. Returns the events, in order.

    To be replaced by the shared grid build of the `sort` workload once it lands. Until then a
    stable counting sort of our own: counts and slots by atomics, an exclusive scan of the counts
    (scan's three-phase Blelloch kernels, ported), the indices scattered in slot order, then ranked
    by index within each cell, so the order is stable whatever order the atomics took."""
    q, cells = device.queue, pl.model.cells
    ls, groups = pl.local_size, _rounded(pl.n, pl.local_size)
    events = [device.cl.enqueue_fill_buffer(q, grid.count, np.uint32(0), 0, 4 * (cells + 1))]
    events.append(built.kernel("grid_count")(q, (groups,), (ls,), params, pos, grid.count, grid.cell_of,
                                             grid.slot_of))
    ins, outs = [grid.count, *grid.scan_in], [grid.cell_start, *grid.scan_out]
    scan_blocks, add_offsets = built.kernel("scan_blocks"), built.kernel("add_offsets")
    for level, size in enumerate(pl.scan_levels):
        sums = ins[level + 1] if level + 1 < len(ins) else grid.sink
        blocks = -(-size // SCAN_BLOCK)
        events.append(scan_blocks(q, (blocks * SCAN_LOCAL,), (SCAN_LOCAL,), ins[level], outs[level], sums,
                                  np.uint32(size)))
    for level in range(len(pl.scan_levels) - 2, -1, -1):
        size = pl.scan_levels[level]
        events.append(add_offsets(q, (_rounded(size, SCAN_LOCAL),), (SCAN_LOCAL,), outs[level], outs[level + 1],
                                  np.uint32(size)))
    events.append(built.kernel("grid_scatter")(q, (groups,), (ls,), params, grid.cell_of, grid.slot_of,
                                               grid.cell_start, grid.unsorted))
    events.append(built.kernel("grid_rank")(q, (groups,), (ls,), params, grid.cell_of, grid.cell_start,
                                            grid.unsorted, grid.order))
    return events


# ---- one step ---------------------------------------------------------------------------------
class Stepper:
    def __init__(self, device, pl: Plan):
        info, cl = device.info, device.cl
        self.device, self.pl, self.cl = device, pl, cl
        require_local_size(pl.local_size, info.max_work_group_size, MAX_WG)
        if pl.variant == "brute-force":
            need = 32 * pl.local_size
            if info.local_mem_bytes is not None and need > info.local_mem_bytes:
                raise Skip(f"brute-force stages {need} bytes of local memory at local_size={pl.local_size}; "
                           f"the device has {info.local_mem_bytes}")
        if pl.variant == "sorted-grid":
            require_local_size(SCAN_LOCAL, info.max_work_group_size, MAX_WG + " (the counting sort's scan)")
        self.built = device.build(KERNEL_FILE, {"SOA": int(pl.soa), "LOCAL_SIZE": pl.local_size,
                                                "SCAN_LOCAL": SCAN_LOCAL, "SCAN_ITEMS": SCAN_ITEMS})
        self.report = device.kernel_report(self.built, COLLIDE[pl.variant])
        if self.report["max_work_group_size"] < pl.local_size:
            raise Skip(f"local_size={pl.local_size} exceeds this kernel's limit ({self.report['max_work_group_size']})")
        block = param_block(pl.model, pl.capacity, pl.write_counts)
        self.params = cl.Buffer(device.ctx, cl.mem_flags.READ_ONLY | cl.mem_flags.COPY_HOST_PTR, hostbuf=block)
        n = max(pl.n, 1)
        self.counts = device.empty((n,), np.uint32)
        self.overflow = None
        if pl.variant == "atomic-cells":
            require_fits(cell_list_bytes(pl), info.max_alloc_bytes, f"capacity={pl.capacity} cell lists")
            self.count = device.empty((pl.model.cells,), np.uint32)
            self.items = device.empty((pl.model.cells * pl.capacity,), np.uint32)
            self.overflow = device.empty((1,), np.uint32)
        if pl.variant == "sorted-grid":
            self.grid = grid_buffers(device, pl)
            self.sorted = self.state() if pl.reorder else None

    def state(self) -> tuple[Any, Any]:
        shape = stored_shape(max(self.pl.n, 1), self.pl.soa)
        return self.device.empty(shape, np.float32), self.device.empty(shape, np.float32)

    def upload(self, x: np.ndarray, v: np.ndarray) -> tuple[Any, Any]:
        pair = self.state()
        for buffer, host in zip(pair, (x, v)):
            self.cl.enqueue_copy(self.device.queue, buffer, pack_state(host, self.pl.soa), is_blocking=True)
        return pair

    def poison(self, pair) -> None:
        words = 3 * self.pl.n if self.pl.soa else 4 * self.pl.n
        for buffer in pair:
            self.device.fill(buffer, np.nan, max(words, 1))  # a particle nobody writes fails the check

    def enqueue(self, src, dst) -> list:
        """One step from src = (pos, vel) into dst; returns the events in order."""
        pl, q, k = self.pl, self.device.queue, self.built.kernel
        ls, groups = pl.local_size, _rounded(pl.n, pl.local_size)
        (pos, vel), (pos_out, vel_out) = src, dst
        if pl.variant == "brute-force":
            return [k("collide_brute")(q, (groups,), (ls,), self.params, pos, vel, pos_out, vel_out, self.counts)]
        if pl.variant == "atomic-cells":
            fill = self.cl.enqueue_fill_buffer
            events = [fill(q, self.count, np.uint32(0), 0, 4 * pl.model.cells),
                      fill(q, self.overflow, np.uint32(0), 0, 4)]
            events.append(k("bin_atomic")(q, (groups,), (ls,), self.params, pos, self.count, self.items,
                                          self.overflow))
            events.append(k("collide_cells")(q, (groups,), (ls,), self.params, pos, vel, pos_out, vel_out,
                                             self.counts, self.count, self.items))
            return events
        events = build_sorted_grid(self.device, self.built, pl, self.params, pos, self.grid)
        order, start = self.grid.order, self.grid.cell_start
        if pl.reorder:
            spos, svel = self.sorted
            events.append(k("reorder")(q, (groups,), (ls,), self.params, pos, vel, order, spos, svel))
            events.append(k("collide_reordered")(q, (groups,), (ls,), self.params, spos, svel, pos_out, vel_out,
                                                 self.counts, order, start))
        else:
            events.append(k("collide_sorted")(q, (groups,), (ls,), self.params, pos, vel, pos_out, vel_out,
                                              self.counts, order, start))
        return events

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
        """The sorted grid's last build, downloaded (tests)."""
        n, cells = self.pl.n, self.pl.model.cells
        return {"order": self.device.download(self.grid.order, (max(n, 1),), np.uint32)[:n],
                "cell_start": self.device.download(self.grid.cell_start, (cells + 1,), np.uint32)}


def make_stepper(device, pl: Plan, x: np.ndarray | None = None, loop_margin: int = 1) -> Stepper:
    """The stepper for a plan (`x` and `loop_margin` size GLSL's loops; unused here)."""
    return Stepper(device, pl)


def setup(cell: Cell, device, inputs: dict) -> Launch:
    pl = plan(cell)
    st = Stepper(device, pl)
    src = st.upload(inputs["x"], inputs["v"])
    dst = st.state()
    st.poison(dst)
    device.synchronize()
    reported = {k: v for k, v in st.report.items() if k not in ("registers", "local_mem_bytes")}
    shared = 32 * pl.local_size if pl.variant == "brute-force" else 0
    return Launch(
        run=lambda: st.enqueue(src, dst),
        outputs=lambda: st.read(dst),
        own_traffic=own_traffic(pl),
        occupancy=occupancy.describe(device.info, pl.local_size, st.report.get("registers"), shared, **reported),
        launch_shape=pl.launch_shape(),
    )


IMPLEMENTATIONS = {name: setup for name in COLLIDE}
