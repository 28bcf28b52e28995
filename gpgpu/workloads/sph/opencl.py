"""sph in OpenCL C (kernels/sph/sph.cl, which includes the shared grid build), on the plan every
language shares. A Stepper builds the program, holds the parameter block and the variant's
buffers, and enqueues one step from a (position, velocity) pair of float4 buffers into another:
the benchmark's setup steps the inputs into its outputs, the simulation ping-pongs two pairs."""

from __future__ import annotations

from typing import Any

import numpy as np

from gpgpu.backends import occupancy
from gpgpu.errors import Skip
from gpgpu.workloads import shared
from gpgpu.workloads.common import require_local_size
from gpgpu.workloads.shared import uniform_grid_opencl as uniform_grid
from gpgpu.workloads.shared.stepping import step_launch
from gpgpu.workloads.sph.geometry import (RADIX_BITS, RADIX_ITEMS, Plan, own_traffic, pack, param_block, plan,
                                          radix_chunks, radix_passes, require_fits)
from gpgpu.workloads.spec import Cell, Launch

KERNEL_FILE = "sph/sph.cl"
VARIANTS = ("brute-force", "grid-counting", "grid-radix", "atomic-buckets")
REPORTED = {"brute-force": "force_brute", "grid-counting": "force_reordered", "grid-radix": "force_reordered",
            "atomic-buckets": "force_buckets"}
MAX_WG = "the device's max work-group size"


def _rounded(n: int, local: int) -> int:
    return max(1, -(-n // local)) * local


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
        if pl.variant in ("grid-counting", "grid-radix"):
            require_local_size(shared.SCAN_LOCAL, info.max_work_group_size, MAX_WG + " (the counting sort's scan)")
        self.built = device.build(KERNEL_FILE, {"LOCAL_SIZE": pl.local_size, "RADIX_BITS": RADIX_BITS,
                                                "RADIX_ITEMS": RADIX_ITEMS, **shared.scan_defines()})
        self.report = device.kernel_report(self.built, REPORTED[pl.variant])
        if self.report["max_work_group_size"] < pl.local_size:
            raise Skip(f"local_size={pl.local_size} exceeds this kernel's limit ({self.report['max_work_group_size']})")
        block = param_block(pl.model, pl.capacity, pl.write_counts)
        self.params = cl.Buffer(device.ctx, cl.mem_flags.READ_ONLY | cl.mem_flags.COPY_HOST_PTR, hostbuf=block)
        n = max(pl.n, 1)
        self.xr = device.empty((n, 4), np.float32)
        self.counts = device.empty((n,), np.uint32)
        self.overflow = None
        if pl.variant == "atomic-buckets":
            require_fits(4 * pl.model.cells * pl.capacity, info.max_alloc_bytes, f"capacity={pl.capacity} buckets")
            self.count = device.empty((pl.model.cells,), np.uint32)
            self.items = device.empty((pl.model.cells * pl.capacity,), np.uint32)
            self.overflow = device.empty((1,), np.uint32)
        if pl.variant == "grid-counting":
            self.grid = uniform_grid.grid_buffers(device, pl.n, pl.model.cells)
        if pl.variant == "grid-radix":
            self.radix = RadixBuffers(device, pl)
        if pl.variant in ("grid-counting", "grid-radix"):
            self.sorted = self.state() if pl.reorder else None

    def state(self) -> tuple[Any, Any]:
        n = max(self.pl.n, 1)
        return self.device.empty((n, 4), np.float32), self.device.empty((n, 4), np.float32)

    def upload(self, x: np.ndarray, v: np.ndarray) -> tuple[Any, Any]:
        pair = self.state()
        for buffer, host in zip(pair, (x, v)):
            self.cl.enqueue_copy(self.device.queue, buffer, pack(host), is_blocking=True)
        return pair

    def poison(self, pair) -> None:
        for buffer in pair:
            self.device.fill(buffer, np.nan, 4 * max(self.pl.n, 1))  # a particle nobody writes fails the check

    def enqueue(self, src, dst) -> list:
        """One step from src = (pos, vel) into dst; returns the events in order."""
        pl, q, k = self.pl, self.device.queue, self.built.kernel
        ls, groups = pl.local_size, _rounded(pl.n, pl.local_size)
        (pos, vel), (pos_out, vel_out) = src, dst
        rng = ((groups,), (ls,))
        if pl.variant == "brute-force":
            return [k("density_brute")(q, *rng, self.params, pos, self.xr, self.counts),
                    k("force_brute")(q, *rng, self.params, self.xr, vel, pos_out, vel_out)]
        if pl.variant == "atomic-buckets":
            fill = self.cl.enqueue_fill_buffer
            return [fill(q, self.count, np.uint32(0), 0, 4 * pl.model.cells),
                    fill(q, self.overflow, np.uint32(0), 0, 4),
                    k("bin_atomic")(q, *rng, self.params, pos, self.count, self.items, self.overflow),
                    k("density_buckets")(q, *rng, self.params, pos, self.count, self.items, self.xr, self.counts),
                    k("force_buckets")(q, *rng, self.params, self.xr, vel, self.count, self.items, pos_out, vel_out)]
        if pl.variant == "grid-radix":
            events = self.radix.enqueue(self, pos)
            order, start = self.radix.order, self.radix.cell_start
        else:
            events = uniform_grid.build_sorted_grid(self.device, self.built, pl.n, ls, self.params, pos, self.grid)
            order, start = self.grid.order, self.grid.cell_start
        if pl.reorder:
            spos, svel = self.sorted
            events.append(k("reorder")(q, *rng, self.params, pos, vel, order, spos, svel))
            pos, vel, kind = spos, svel, "reordered"
        else:
            kind = "sorted"
        events.append(k(f"density_{kind}")(q, *rng, self.params, pos, order, start, self.xr, self.counts))
        events.append(k(f"force_{kind}")(q, *rng, self.params, self.xr, vel, order, start, pos_out, vel_out))
        return events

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
            n, cells = self.pl.n, self.pl.model.cells
            return {"order": self.device.download(self.radix.order, (max(n, 1),), np.uint32)[:n],
                    "cell_start": self.device.download(self.radix.cell_start, (cells + 1,), np.uint32)}
        return uniform_grid.download(self.device, self.grid, self.pl.n)


class RadixBuffers:
    """grid-radix's build: an LSD radix sort of (cell id, index) pairs, RADIX_BITS per pass over
    the bits of the largest cell id (sph.cl says how a pass is stable), then cell_start by a binary
    search per cell. order / cell_start mean what the counting sort's do."""

    def __init__(self, device, pl: Plan):
        n, cells = max(pl.n, 1), pl.model.cells
        self.n, self.cells = pl.n, cells
        self.chunks = radix_chunks(pl.n)
        self.passes = radix_passes(cells)
        self.keys = [device.empty((n,), np.uint32) for _ in range(2)]
        self.values = [device.empty((n,), np.uint32) for _ in range(2)]
        size = (1 << RADIX_BITS) * self.chunks
        self.hist, self.offsets = device.empty((size,), np.uint32), device.empty((size,), np.uint32)
        self.scan = uniform_grid.scan_buffers(device, size)
        self.cell_start = device.empty((cells + 1,), np.uint32)
        self.order = self.values[self.passes % 2]  # where the last pass leaves the indices

    def enqueue(self, st: "Stepper", pos) -> list:
        q, k, ls = st.device.queue, st.built.kernel, st.pl.local_size
        chunk_range = ((_rounded(self.chunks, ls),), (ls,))
        events = [k("radix_keys")(q, (_rounded(self.n, ls),), (ls,), st.params, pos, self.keys[0], self.values[0])]
        levels, ins, outs, sink = self.scan
        for p in range(self.passes):
            shift, src, dst = np.uint32(RADIX_BITS * p), p % 2, (p + 1) % 2
            chunks = np.uint32(self.chunks)
            events.append(k("radix_count")(q, *chunk_range, st.params, self.keys[src], self.hist, shift, chunks))
            events += uniform_grid.exclusive_scan(st.device, st.built, levels, [self.hist, *ins], [self.offsets, *outs],
                                                  sink)
            events.append(k("radix_scatter")(q, *chunk_range, st.params, self.keys[src], self.values[src], self.offsets,
                                             self.keys[dst], self.values[dst], shift, chunks))
        sorted_keys = self.keys[self.passes % 2]
        events.append(k("radix_cell_start")(q, (_rounded(self.cells + 1, ls),), (ls,), st.params, sorted_keys,
                                            self.cell_start, np.uint32(self.cells)))
        return events


def make_stepper(device, pl: Plan, x: np.ndarray | None = None, loop_margin: int = 1) -> Stepper:
    """The stepper for a plan (`x` and `loop_margin` size GLSL's loops; unused here)."""
    return Stepper(device, pl)


def setup(cell: Cell, device, inputs: dict) -> Launch:
    pl = plan(cell)
    st = Stepper(device, pl)
    reported = {k: v for k, v in st.report.items() if k not in ("registers", "local_mem_bytes")}
    shared_bytes = 32 * pl.local_size if pl.variant == "brute-force" else 0
    return step_launch(device, st, inputs, own_traffic(pl),
                       occupancy.describe(device.info, pl.local_size, st.report.get("registers"), shared_bytes,
                                          **reported),
                       pl.launch_shape())


IMPLEMENTATIONS = {name: setup for name in VARIANTS}
UNSUPPORTED = {"warp-example": "Warp's example_sph runs on the warp backend only"}
