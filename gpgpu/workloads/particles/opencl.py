"""particles in OpenCL C (kernels/particles/particles.cl), on the plan every language shares.

A Stepper builds the program, holds the parameter block and the grid's buffers, and enqueues one
step from a (position, velocity) pair of buffers into another: the benchmark's setup steps the
inputs into its outputs, the simulation ping-pongs two pairs."""

from __future__ import annotations

from typing import Any

import numpy as np

from gpgpu.backends import occupancy
from gpgpu.errors import Skip
from gpgpu.workloads.common import require_local_size
from gpgpu.workloads.shared import uniform_grid_opencl as uniform_grid
from gpgpu.workloads.shared.stepping import step_launch
from gpgpu.workloads.particles.geometry import (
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
            self.grid = uniform_grid.grid_buffers(device, pl.n, pl.model.cells)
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
        events = uniform_grid.build_sorted_grid(self.device, self.built, pl.n, pl.local_size, self.params, pos,
                                                self.grid)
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
        return uniform_grid.download(self.device, self.grid, self.pl.n)


def make_stepper(device, pl: Plan, x: np.ndarray | None = None, loop_margin: int = 1) -> Stepper:
    """The stepper for a plan (`x` and `loop_margin` size GLSL's loops; unused here)."""
    return Stepper(device, pl)


def setup(cell: Cell, device, inputs: dict) -> Launch:
    pl = plan(cell)
    st = Stepper(device, pl)
    reported = {k: v for k, v in st.report.items() if k not in ("registers", "local_mem_bytes")}
    shared = 32 * pl.local_size if pl.variant == "brute-force" else 0
    return step_launch(device, st, inputs, own_traffic(pl),
                       occupancy.describe(device.info, pl.local_size, st.report.get("registers"), shared,
                                          **reported),
                       pl.launch_shape())


IMPLEMENTATIONS = {name: setup for name in COLLIDE}
UNSUPPORTED = {"warp-example": "Warp's example_dem runs on the warp backend only"}
