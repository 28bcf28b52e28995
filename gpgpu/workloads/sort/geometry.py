"""Launch geometry every sort implementation shares, so OpenCL, GLSL and Warp do the same work:
the grid's key bits, the radix passes and their blocks, the multi-level scans' levels, the
counting sort's fix-up (small cells per work-item, long ones per work-group), the defines the
kernels take, the local memory they need, and each variant's own traffic."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from gpgpu.errors import Skip
from gpgpu.workloads.common import require_local_size
from gpgpu.workloads.spec import Cell, Traffic

SMALL_CELL = 32  # counting fix-up: a cell of up to this many particles is sorted by one work-item
BIG_GROUPS_PER_UNIT = 4  # work-groups per compute unit that sort the longer cells
DEFAULT_UNITS = 64  # where a device does not say how many compute units it has


@dataclass(frozen=True)
class Plan:
    variant: str
    n: int
    grid: int
    cells: int  # G^3
    key_bits: int  # bits of the largest cell id
    local_size: int
    items: int
    block: int  # keys a work-group takes: local_size x items (radix passes, scan blocks)
    radix_bits: int
    passes: int  # radix passes: ceil(key_bits / radix_bits) (0 when there is one cell)
    scan_levels: tuple[int, ...]  # values scanned per level (counting: G^3 + 1; radix: digits x blocks)
    big_groups: int  # counting: work-groups of the long-cell fix-up (0: no cell can be long)

    @property
    def digits(self) -> int:
        return 1 << self.radix_bits

    @property
    def blocks(self) -> int:
        """Blocks of a radix pass."""
        return math.ceil(self.n / self.block)

    def launch_shape(self) -> dict:
        shape = {"n": self.n, "cells": self.cells, "local_size": self.local_size, "items_per_thread": self.items,
                 "block": self.block, "scan_levels": list(self.scan_levels), "key_bits": self.key_bits}
        if self.variant == "radix":
            shape.update(radix_bits=self.radix_bits, digits=self.digits, passes=self.passes, blocks=self.blocks)
        else:
            shape.update(small_cell=SMALL_CELL, big_groups=self.big_groups)
        return shape


def scan_levels(size: int, block: int) -> tuple[int, ...]:
    """Values scanned at each level of a three-phase scan: size, its block sums, ... (<= block on top)."""
    levels = [size]
    while levels[-1] > block:
        levels.append(math.ceil(levels[-1] / block))
    return tuple(levels)


def plan(cell: Cell, compute_units: int | None = None) -> Plan:
    p = cell.p
    n, grid, ls, items = p["n"], p["grid"], p["local_size"], p["items_per_thread"]
    if ls & (ls - 1):
        raise Skip(f"sort's block scans are trees over a power-of-two group: local_size={ls} is not one")
    radix_bits = p.get("radix_bits", 6)
    cells = grid ** 3
    key_bits = (cells - 1).bit_length()
    block = ls * items
    passes = math.ceil(key_bits / radix_bits)
    if cell.variant == "radix":
        levels = scan_levels((1 << radix_bits) * math.ceil(n / block), block)
        big = 0
    else:
        levels = scan_levels(cells + 1, block)
        big = min(math.ceil(n / (SMALL_CELL + 1)) if n > SMALL_CELL else 0,
                  BIG_GROUPS_PER_UNIT * (compute_units or DEFAULT_UNITS))
    return Plan(cell.variant, n, grid, cells, key_bits, ls, items, block, radix_bits, passes, levels, big)


def defines(pl: Plan) -> dict[str, int]:
    """The kernels' defines (the grid is a kernel argument: one build serves every grid). A counting
    build gets one-bit digits: sort.cl is one program, and its radix kernels' local arrays
    (digits x local_size words) must not fail a counting build."""
    bits = pl.radix_bits if pl.variant == "radix" else 1
    return {"LOCAL_SIZE": pl.local_size, "ITEMS": pl.items, "BLOCK_ELEMENTS": pl.block,
            "RADIX_BITS": bits, "DIGITS": 1 << bits, "SMALL_CELL": SMALL_CELL}


def pad(i: int) -> int:
    """Local-memory words of a padded tile of i words (one skipped every 32, as scan's PAD)."""
    return i + (i >> 5)


def local_bytes(pl: Plan) -> int:
    """Local memory of the largest work-group of the variant: the scan's tile and tree; radix's
    scatter has the key and value tiles, the (digit, work-item) count matrix, its group scan and
    the digit starts."""
    scan = 4 * (pad(pl.block) + pl.local_size + 4)
    if pl.variant != "radix":
        return scan
    return max(scan, 4 * (2 * pad(pl.block) + pad(pl.digits * pl.local_size) + pl.local_size + pl.digits + 4))


def check_launch(pl: Plan, max_group: int | None, local_limit: int | None, what: str) -> int:
    """Skips a launch the device cannot take; returns the local memory it needs."""
    require_local_size(pl.local_size, max_group, what)
    need = local_bytes(pl)
    if local_limit is not None and need > local_limit:
        digits = f" and {pl.digits} digits (radix_bits={pl.radix_bits})" if pl.variant == "radix" else ""
        raise Skip(f"sort/{pl.variant} needs {need} bytes of local memory for local_size={pl.local_size} x "
                   f"items_per_thread={pl.items}{digits}; the device has {local_limit}")
    return need


def bitonic_steps(k: int, local_size: int) -> int:
    """Loop iterations one work-item runs to sort a segment of k keys by the all-ascending
    bitonic network (log P (log P + 1) / 2 steps over P = next power of two >= k, each step
    P / 2 comparators shared by the group)."""
    if k <= 1:
        return 0
    log_p = (k - 1).bit_length()
    return log_p * (log_p + 1) // 2 * math.ceil((1 << log_p) / 2 / local_size)


def heap_steps(k: int) -> int:
    """Loop iterations of a heap sort of k keys on one work-item (build + k sift-downs)."""
    return 0 if k <= 1 else 2 * k * ((k - 1).bit_length() + 1)


def fixup_loop_bound(pl: Plan, counts: np.ndarray, cooperative: bool) -> int:
    """The longest loop one invocation of the counting fix-up runs, for these inputs' cell counts:
    an insertion sort of a small cell, or (cooperative) a work-group's share of the long cells
    (each group may draw the longest ones) or (not cooperative) one heap sort."""
    if counts.size == 0:
        return 0
    small = counts[counts <= SMALL_CELL]
    longest_small = int(small.max()) if small.size else 0
    bound = longest_small * (longest_small + 1) // 2
    big = counts[counts > SMALL_CELL]
    if big.size:
        k = int(big.max())
        if cooperative:
            bound = max(bound, math.ceil(big.size / max(pl.big_groups, 1)) * (bitonic_steps(k, pl.local_size) + 1))
        else:
            bound = max(bound, heap_steps(k))
    return bound


def worst_fixup_loop_bound(pl: Plan, cooperative: bool) -> int:
    """fixup_loop_bound for cell counts nobody knows yet: every particle in one cell, or as many
    cells just over SMALL_CELL as there are particles for, dealt to the groups (an upper bound:
    a group's segments hold at most n particles)."""
    if pl.n <= 1:
        return 0
    if not cooperative:
        return heap_steps(pl.n)
    listed = pl.n // (SMALL_CELL + 1)
    shares = math.ceil(listed / max(pl.big_groups, 1))
    return bitonic_steps(pl.n, pl.local_size) + 1 + shares * (bitonic_steps(SMALL_CELL + 1, pl.local_size) + 1)


def own_traffic(pl: Plan) -> Traffic:
    """Bytes the variant moves (a model: gathers and atomics counted once each, caches ignored).

    counting: positions read; cells and ranks written, then read by the scatter with cell_start;
    one atomic read-modify-write per particle; the counts cleared, scanned (three-phase: read
    twice, written twice) into cell_start; order written by the scatter, then read and written
    once more by the per-cell fix-up.
    radix: positions read, keys and values written; per pass the keys read by the histogram, the
    (digit, block) histogram written, scanned and read back, keys and values read and written by
    the scatter; then the sorted keys read once for the cell bounds (first and last cleared, the
    boundaries written), the counts formed and scanned into cell_start."""
    n, c1 = pl.n, pl.cells + 1
    if pl.variant == "radix":
        hist = 4 * pl.digits * pl.blocks
        upper = 4 * sum(pl.scan_levels[1:])
        per_pass_read = 4 * n + 2 * hist + 2 * upper + hist + 8 * n
        per_pass_write = hist + 2 * hist + 2 * upper + 8 * n
        cell_upper = 4 * sum(scan_levels(c1, pl.block)[1:])
        bounds_read = 4 * n + 8 * c1 + 8 * c1 + 2 * cell_upper  # keys; first and last; the counts' scan
        bounds_write = 8 * c1 + 8 * min(n, pl.cells) + 4 * c1 + 8 * c1 + 2 * cell_upper
        return Traffic(16 * n + pl.passes * per_pass_read + bounds_read,
                       8 * n + pl.passes * per_pass_write + bounds_write, kind="copy")
    upper = 4 * sum(pl.scan_levels[1:])
    read = 16 * n + 4 * n + 8 * n + 4 * n + 8 * c1 + 2 * upper + 4 * c1 + 4 * n
    write = 8 * n + 4 * n + 4 * c1 + 8 * c1 + 2 * upper + 4 * n + 4 * n
    return Traffic(read, write, kind="copy")
