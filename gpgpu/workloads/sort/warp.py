"""sort in NVIDIA Warp (kernels/sort/sort_warp.py), on the launch geometry every language shares.

Warp runs a CPU kernel on one thread (effective block_dim 1): the tile kernels take their whole
block on that thread and local_size means nothing there (the harness runs the first value swept);
the block itself (local_size x items_per_thread keys) is a compile-time tile shape either way.

`GridBuilder` is the host side other workloads reuse:

    builder = GridBuilder(device, n, grid, variant="radix", local_size=64, items_per_thread=16,
                          radix_bits=6)                 # or variant="counting" / "library"
    order, cell_start = builder.enqueue(positions)     # wp.arrays of uint32: n (library: 2n, the
                                                       # first n are the order), grid^3 + 1

positions is a wp.array of n wp.vec4 (x, y, z, w) on the device (an (n, 4) float32 array is
viewed as one); the grid is the box [-1, 1)^3 cut into grid^3 cells. Launches are recorded once per
positions array and replayed.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from gpgpu.backends import kernelsrc, occupancy
from gpgpu.errors import Skip
from gpgpu.workloads.sort import ORIGIN, inv_cell
from gpgpu.workloads.common import require_local_size
from gpgpu.workloads.sort.geometry import Plan, own_traffic, plan
from gpgpu.workloads.spec import Cell, Launch

KERNELS = "sort/sort_warp.py"
ADD_GROUP = 256
SIMT_BLOCK = 256  # block_dim of the one-thread-per-item kernels on CUDA


def tile_shared_bytes(pl: Plan) -> int:
    """Shared memory of the largest tile kernel on CUDA (an estimate): the radix scatter's sorted
    keys and values, its two gather index tiles and its scatter index tile; the scan's block."""
    return 20 * pl.block if pl.variant == "radix" else 4 * pl.block


class Scan:
    """The multi-level exclusive scan of `size` uint32 values: tile block scans, then offsets added."""

    def __init__(self, device, kernels, size: int, block: int, local_size: int):
        self.device, self.block, self.local_size = device, block, local_size
        self.scan_blocks = kernels.block_scan_kernel(block)
        self.add_offsets = kernels.add_offsets
        self.levels = [size]
        while self.levels[-1] > block:
            self.levels.append(-(-self.levels[-1] // block))
        self.ins = [None] + [device.empty((s,), np.uint32) for s in self.levels[1:]]
        self.outs = [None] + [device.empty((s,), np.uint32) for s in self.levels[1:]]
        self.sink = device.empty((1,), np.uint32)

    def commands(self, x, out) -> list:
        d, ins, outs = self.device, [x, *self.ins[1:]], [out, *self.outs[1:]]
        commands = []
        for level, size in enumerate(self.levels):
            sums = ins[level + 1] if level + 1 < len(ins) else self.sink
            commands.append(d.launch(self.scan_blocks, [-(-size // self.block)], [ins[level], outs[level], sums],
                                     block_dim=self.local_size, tiled=True).launch)
        for level in range(len(self.levels) - 2, -1, -1):
            size = self.levels[level]
            commands.append(d.launch(self.add_offsets, size, [outs[level], outs[level + 1], size, self.block],
                                     block_dim=ADD_GROUP).launch)
        return commands


class GridBuilder:
    """The grid build of sort/<variant> ("counting", "radix" or "library") for n particles."""

    def __init__(self, device, n: int, grid: int, variant: str = "radix", local_size: int = 64,
                 items_per_thread: int = 16, radix_bits: int = 6, tiles: bool | None = None):
        """tiles (radix): the tile kernels (a block per CUDA block: tile_sort in shared memory), or
        one thread looping over each block's keys; default: tiles where a block has more than one
        thread (CUDA), loops where it has one (CPU), which the tile kernels would run serially anyway."""
        self.kernels = kernelsrc.warp_module(KERNELS)
        params = {"n": n, "grid": grid, "local_size": local_size, "items_per_thread": items_per_thread}
        if variant == "radix":
            params["radix_bits"] = radix_bits
        self.plan = pl = plan(Cell("sort", "counting" if variant == "library" else variant, device.info.slug,
                                   tuple(params.items())), device.info.compute_units)
        self.device, self.variant, info = device, variant, device.info
        self.block_dim = device.effective_block_dim(local_size)
        self.tiles = self.block_dim > 1 if tiles is None else tiles
        if info.kind != "cpu" and variant != "library":
            # Warp's tiles, not sort.cl's count matrix: only the block limit and the tiles' bytes
            require_local_size(local_size, info.max_work_group_size, "Warp's CUDA block limit")
            if info.local_mem_bytes and tile_shared_bytes(pl) > info.local_mem_bytes:
                raise Skip(f"a block of {pl.block} keys needs about {tile_shared_bytes(pl)} bytes of shared memory "
                           f"for its tiles; the device has {info.local_mem_bytes}")
        self.origin, self.inv_cell = float(np.float32(ORIGIN)), float(inv_cell(grid))
        self.cell_start = device.empty((pl.cells + 1,), np.uint32)
        if variant != "counting":  # cell_start from the sorted keys' boundaries
            self.first, self.last = device.empty((pl.cells + 1,), np.uint32), device.empty((pl.cells + 1,), np.uint32)
            self.counts = device.empty((pl.cells + 1,), np.uint32)
            self.cell_scan = Scan(device, self.kernels, pl.cells + 1, pl.block, local_size)
        self._recorded: tuple[Any, list, Any] | None = None
        if variant == "library":
            # radix_sort_pairs sorts in place and takes 2n of storage for each array (its scratch)
            self.keys, self.order = device.empty((2 * n,), np.uint32), device.empty((2 * n,), np.uint32)
        elif variant == "radix":
            self.order = device.empty((n,), np.uint32)
            self.keys = [device.empty((n,), np.uint32), device.empty((n,), np.uint32)]
            self.values = [device.empty((n,), np.uint32), device.empty((n,), np.uint32)]
            self.values[pl.passes % 2] = self.order  # the pair the last pass writes (the first when none)
            entries = pl.digits * pl.blocks
            self.hist, self.offsets = device.empty((entries,), np.uint32), device.empty((entries,), np.uint32)
            self.bases = device.empty((entries,), np.int32)
            self.scan = Scan(device, self.kernels, entries, pl.block, local_size)
        else:
            self.order = device.empty((n,), np.uint32)
            self.cells, self.rank = device.empty((n,), np.uint32), device.empty((n,), np.uint32)
            self.count = device.empty((pl.cells + 1,), np.uint32)
            self.scan = Scan(device, self.kernels, pl.cells + 1, pl.block, local_size)

    def _launch(self, kernel, dim, inputs, tiled: bool = False):
        return self.device.launch(kernel, dim, inputs, block_dim=self.block_dim if tiled else SIMT_BLOCK,
                                  tiled=tiled).launch

    def _record(self, positions) -> list:
        k, pl = self.kernels, self.plan
        frame = (self.origin, self.inv_cell, pl.grid)
        if self.variant == "counting":
            return [self.count.zero_,
                    self._launch(k.cell_histogram, pl.n, [positions, self.cells, self.rank, self.count, *frame]),
                    *self.scan.commands(self.count, self.cell_start),
                    self._launch(k.counting_scatter, pl.n, [self.cells, self.rank, self.cell_start, self.order]),
                    self._launch(k.sort_cells, pl.cells, [self.cell_start, self.order])]
        if self.variant == "library":
            import warp as wp

            keys, values, n, bits = self.keys, self.order, pl.n, pl.key_bits

            def sort() -> None:
                if bits:
                    wp.utils.radix_sort_pairs(keys, values, n, 0, bits)

            return [self._launch(k.cell_keys, pl.n, [positions, keys, values, *frame]), sort,
                    *self._cell_start_commands(keys)]
        mask = pl.digits - 1
        commands = [self._launch(k.cell_keys, pl.n, [positions, self.keys[0], self.values[0], *frame])]
        for p in range(pl.passes):
            src, dst, shift = p % 2, 1 - p % 2, p * pl.radix_bits
            pair = [self.keys[src], self.values[src], self.keys[dst], self.values[dst]]
            commands.append(self.hist.zero_)
            if self.tiles:
                commands += [
                    self._launch(k.radix_histogram_kernel(pl.block), [pl.blocks],
                                 [self.keys[src], self.hist, pl.n, shift, mask, pl.blocks], True),
                    *self.scan.commands(self.hist, self.offsets),
                    self._launch(k.radix_bases, pl.blocks, [self.hist, self.offsets, self.bases, pl.blocks,
                                                            pl.digits]),
                    self._launch(k.radix_scatter_kernel(pl.block), [pl.blocks],
                                 [*pair, self.bases, pl.n, shift, mask, pl.blocks], True)]
            else:
                commands += [
                    self._launch(k.radix_histogram_serial, pl.blocks,
                                 [self.keys[src], self.hist, pl.n, shift, mask, pl.blocks, pl.block]),
                    *self.scan.commands(self.hist, self.offsets),
                    self._launch(k.radix_scatter_serial, pl.blocks,
                                 [*pair, self.offsets, pl.n, shift, mask, pl.blocks, pl.block])]
        return commands + self._cell_start_commands(self.keys[pl.passes % 2])

    def _cell_start_commands(self, keys) -> list:
        """cell_start from sorted keys: each cell's bounds, their differences, scanned."""
        k, pl = self.kernels, self.plan
        return [self.first.zero_, self.last.zero_,
                self._launch(k.cell_bounds, pl.n + 1, [keys, self.first, self.last, pl.n]),
                self._launch(k.cell_counts, pl.cells + 1, [self.first, self.last, self.counts, pl.cells]),
                *self.cell_scan.commands(self.counts, self.cell_start)]

    def enqueue(self, positions) -> tuple[Any, Any]:
        """Launch the build on `positions` (n wp.vec4); returns (order, cell_start) arrays."""
        import warp as wp

        if self._recorded is None or self._recorded[0] is not positions:
            vec4 = positions if positions.dtype == wp.vec4 else self.device.view(
                positions.reshape((positions.size,)), wp.vec4)
            self._recorded = (positions, self._record(vec4), vec4)  # the view kept alive with its launches
        for command in self._recorded[1]:
            command()
        return self.order, self.cell_start


def setup(cell: Cell, device, inputs: dict) -> Launch:
    info, host = device.info, inputs["positions"]
    p = cell.p
    builder = GridBuilder(device, p["n"], p["grid"], cell.variant, p.get("local_size", 64),
                          p.get("items_per_thread", 16), p.get("radix_bits", 6))
    pl: Plan = builder.plan
    positions = device.input_buffer(host, p["host_memory"])
    builder.order.fill_(0xFFFFFFFF)  # poisoned
    builder.cell_start.fill_(0xFFFFFFFF)

    def run() -> None:
        builder.enqueue(positions.arg)

    def outputs() -> dict:
        return {"order": device.download(builder.order, (builder.order.shape[0],), np.uint32)[:pl.n].copy(),
                "cell_start": device.download(builder.cell_start, (pl.cells + 1,), np.uint32)}

    def end_to_end() -> None:
        positions.upload()
        run()
        outputs()

    if cell.variant == "library":
        return Launch(run=run, outputs=outputs, end_to_end=end_to_end,
                      launch_shape={"call": "warp.utils.radix_sort_pairs(keys, values, n, 0, key_bits) + "
                                            "cell_start from the sorted keys' bounds", "n": pl.n, "cells": pl.cells,
                                    "key_bits": pl.key_bits})
    shared = tile_shared_bytes(pl)
    return Launch(run=run, outputs=outputs, end_to_end=end_to_end, own_traffic=own_traffic(pl),
                  occupancy=occupancy.describe(info, pl.local_size, None, shared, block_dim=builder.block_dim,
                                               shared_bytes_source="estimate"),
                  launch_shape={**pl.launch_shape(), "block_dim": builder.block_dim,
                                "radix_blocks": "tiles" if builder.tiles else "a thread per block"})


IMPLEMENTATIONS = {"counting": setup, "radix": setup, "library": setup}
