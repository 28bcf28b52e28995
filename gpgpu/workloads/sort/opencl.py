"""sort in OpenCL C (kernels/sort/sort.cl): the counting and radix grid builds.

`GridBuilder` is the host side other workloads reuse: it owns the kernels and the scratch buffers
of one (n, grid, variant, launch shape) and enqueues the whole build on a positions buffer:

    builder = GridBuilder(device, n, grid, variant="radix", local_size=64, items_per_thread=16,
                          radix_bits=6)
    order, cell_start = builder.enqueue(positions)   # cl.Buffers: n uint32, grid^3 + 1 uint32
    builder.events                                    # the enqueued events, first to last

positions is a cl.Buffer of n float4 (x, y, z, w); the grid is the box [-1, 1)^3 cut into grid^3
cells (sort's ORIGIN and BOX). Nothing is read back; the caller's queue order makes the next
kernel see the result.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from gpgpu.backends import occupancy
from gpgpu.errors import Skip
from gpgpu.workloads.sort import ORIGIN, inv_cell
from gpgpu.workloads.sort.geometry import Plan, check_launch, defines, own_traffic, plan
from gpgpu.workloads.spec import Cell, Launch

KERNEL_FILE = "sort/sort.cl"
ADD_GROUP = 256  # work-group of the element-wise add_offsets pass


def _round_up(count: int, group: int) -> int:
    return max(1, -(-count // group)) * group


class Scan:
    """The multi-level exclusive scan of `size` uint32 values (three phases per level, as the scan
    workload's blelloch-local): level buffers allocated once, enqueued on any input/output."""

    def __init__(self, device, built, size: int, block: int, local_size: int):
        self.device, self.block, self.local_size = device, block, local_size
        self.scan_blocks, self.add_offsets = built.kernel("scan_blocks"), built.kernel("add_offsets")
        self.levels = [size]
        while self.levels[-1] > block:
            self.levels.append(-(-self.levels[-1] // block))
        self.ins = [None] + [device.empty((s,), np.uint32) for s in self.levels[1:]]
        self.outs = [None] + [device.empty((s,), np.uint32) for s in self.levels[1:]]
        self.sink = device.empty((1,), np.uint32)  # the top level's own total: nobody reads it

    def enqueue(self, x, out) -> list:
        q, ls, events = self.device.queue, self.local_size, []
        ins, outs = [x, *self.ins[1:]], [out, *self.outs[1:]]
        for level, size in enumerate(self.levels):
            sums = ins[level + 1] if level + 1 < len(ins) else self.sink
            groups = -(-size // self.block)
            events.append(self.scan_blocks(q, (groups * ls,), (ls,), ins[level], outs[level], sums, np.uint32(size)))
        for level in range(len(self.levels) - 2, -1, -1):
            size = self.levels[level]
            events.append(self.add_offsets(q, (_round_up(size, ADD_GROUP),), (ADD_GROUP,), outs[level],
                                           outs[level + 1], np.uint32(size)))
        return events


class GridBuilder:
    """The grid build of sort/<variant> ("counting" or "radix") for n particles on a grid^3 grid."""

    def __init__(self, device, n: int, grid: int, variant: str = "radix", local_size: int = 64,
                 items_per_thread: int = 16, radix_bits: int = 6):
        params = {"n": n, "grid": grid, "local_size": local_size, "items_per_thread": items_per_thread}
        if variant == "radix":
            params["radix_bits"] = radix_bits
        self.plan = plan(Cell("sort", variant, device.info.slug, tuple(params.items())), device.info.compute_units)
        self.device, pl, info = device, self.plan, device.info
        self.local_bytes = check_launch(pl, info.max_work_group_size, info.local_mem_bytes,
                                        "the device's max work-group size")
        self.built = device.build(KERNEL_FILE, defines(pl))
        self.kernel_name = "radix_scatter" if variant == "radix" else "sort_big_cells"
        report = device.kernel_report(self.built, self.kernel_name)
        if report["max_work_group_size"] < pl.local_size:
            raise Skip(f"local_size={pl.local_size} exceeds this kernel's limit ({report['max_work_group_size']})")
        self.report = report
        self.origin, self.inv_cell = np.float32(ORIGIN), inv_cell(grid)
        self.grid, self.cells_arg = np.uint32(grid), np.uint32(pl.cells)
        self.order = device.empty((n,), np.uint32)
        self.cell_start = device.empty((pl.cells + 1,), np.uint32)
        self.events: list = []
        if variant == "radix":
            self._radix_buffers()
        else:
            self._counting_buffers()

    # ---- counting ------------------------------------------------------------------------
    def _counting_buffers(self) -> None:
        d, pl = self.device, self.plan
        self.cells = d.empty((pl.n,), np.uint32)
        self.rank = d.empty((pl.n,), np.uint32)
        self.count = d.empty((pl.cells + 1,), np.uint32)  # the last stays 0: its scan is the total
        self.big_list = d.empty((max(pl.cells, 1),), np.uint32)
        self.big_count = d.empty((1,), np.uint32)
        self.scan = Scan(d, self.built, pl.cells + 1, pl.block, pl.local_size)

    def _enqueue_counting(self, positions) -> list:
        d, pl, k, q = self.device, self.plan, self.built.kernel, self.device.queue
        cl, ls, n = d.cl, pl.local_size, np.uint32(pl.n)
        events = [cl.enqueue_fill_buffer(q, self.count, np.uint32(0), 0, 4 * (pl.cells + 1)),
                  cl.enqueue_fill_buffer(q, self.big_count, np.uint32(0), 0, 4)]
        events.append(k("cell_histogram")(q, (_round_up(pl.n, ls),), (ls,), positions, self.cells, self.rank,
                                          self.count, n, self.origin, self.inv_cell, self.grid))
        events += self.scan.enqueue(self.count, self.cell_start)
        events.append(k("counting_scatter")(q, (_round_up(pl.n, ls),), (ls,), self.cells, self.rank,
                                            self.cell_start, self.order, n))
        events.append(k("sort_small_cells")(q, (_round_up(pl.cells, ls),), (ls,), self.cell_start, self.order,
                                            self.big_list, self.big_count, self.cells_arg))
        if pl.big_groups:
            events.append(k("sort_big_cells")(q, (pl.big_groups * ls,), (ls,), self.cell_start, self.order,
                                              self.big_list, self.big_count))
        return events

    # ---- radix ---------------------------------------------------------------------------
    def _radix_buffers(self) -> None:
        d, pl = self.device, self.plan
        self.keys = [d.empty((pl.n,), np.uint32), d.empty((pl.n,), np.uint32)]
        self.values = [d.empty((pl.n,), np.uint32), d.empty((pl.n,), np.uint32)]
        entries = pl.digits * pl.blocks
        self.hist, self.offsets = d.empty((entries,), np.uint32), d.empty((entries,), np.uint32)
        self.scan = Scan(d, self.built, entries, pl.block, pl.local_size)
        self.values[pl.passes % 2] = self.order  # the pair the last pass writes (the first when none)
        self.first, self.last = d.empty((pl.cells + 1,), np.uint32), d.empty((pl.cells + 1,), np.uint32)
        self.counts = d.empty((pl.cells + 1,), np.uint32)
        self.cell_scan = Scan(d, self.built, pl.cells + 1, pl.block, pl.local_size)

    def _enqueue_radix(self, positions) -> list:
        pl, k, q = self.plan, self.built.kernel, self.device.queue
        ls, n, blocks = pl.local_size, np.uint32(pl.n), np.uint32(pl.blocks)
        events = [k("cell_keys")(q, (_round_up(pl.n, ls),), (ls,), positions, self.keys[0], self.values[0], n,
                                 self.origin, self.inv_cell, self.grid)]
        for p in range(pl.passes):
            src, dst, shift = p % 2, 1 - p % 2, np.uint32(p * pl.radix_bits)
            events.append(k("radix_histogram")(q, (pl.blocks * ls,), (ls,), self.keys[src], self.hist, n, shift,
                                               blocks))
            events += self.scan.enqueue(self.hist, self.offsets)
            events.append(k("radix_scatter")(q, (pl.blocks * ls,), (ls,), self.keys[src], self.values[src],
                                             self.keys[dst], self.values[dst], self.offsets, n, shift, blocks))
        keys, cl, words = self.keys[pl.passes % 2], self.device.cl, 4 * (pl.cells + 1)
        events += [cl.enqueue_fill_buffer(q, self.first, np.uint32(0), 0, words),
                   cl.enqueue_fill_buffer(q, self.last, np.uint32(0), 0, words),
                   k("cell_bounds")(q, (_round_up(pl.n + 1, ls),), (ls,), keys, self.first, self.last, n),
                   k("cell_counts")(q, (_round_up(pl.cells + 1, ls),), (ls,), self.first, self.last, self.counts,
                                    self.cells_arg)]
        events += self.cell_scan.enqueue(self.counts, self.cell_start)
        return events

    # ---- both ----------------------------------------------------------------------------
    def enqueue(self, positions) -> tuple[Any, Any]:
        """Enqueue the build on `positions` (n float4); returns (order, cell_start) buffers."""
        if self.plan.variant == "radix":
            self.events = self._enqueue_radix(positions)
        else:
            self.events = self._enqueue_counting(positions)
        return self.order, self.cell_start


def setup(cell: Cell, device, inputs: dict) -> Launch:
    info, host = device.info, inputs["positions"]
    p = cell.p
    builder = GridBuilder(device, p["n"], p["grid"], cell.variant, p["local_size"], p["items_per_thread"],
                          p.get("radix_bits", 6))
    pl: Plan = builder.plan
    positions = device.input_buffer(host, p["host_memory"])
    for buffer, size in ((builder.order, pl.n), (builder.cell_start, pl.cells + 1)):
        device.cl.enqueue_fill_buffer(device.queue, buffer, np.uint32(0xFFFFFFFF), 0, 4 * size)  # poisoned

    def run():
        builder.enqueue(positions.arg)
        return builder.events

    def outputs() -> dict:
        return {"order": device.download(builder.order, (pl.n,), np.uint32),
                "cell_start": device.download(builder.cell_start, (pl.cells + 1,), np.uint32)}

    def end_to_end():
        positions.upload()
        run()
        outputs()

    report = builder.report
    reported = {k: v for k, v in report.items() if k not in ("registers", "local_mem_bytes")}
    return Launch(run=run, outputs=outputs, end_to_end=end_to_end, own_traffic=own_traffic(pl),
                  occupancy=occupancy.describe(info, pl.local_size, report.get("registers"), builder.local_bytes,
                                               **reported),
                  launch_shape=pl.launch_shape())


IMPLEMENTATIONS = {"counting": setup, "radix": setup}
