"""Launch geometry every scan implementation shares, so the three languages do the same work:
the levels of the multi-level scans, the block count of the single pass, the serial chain the
float check allows, and each variant's own traffic."""

from __future__ import annotations

import math
from dataclasses import dataclass

from gpgpu.errors import Skip
from gpgpu.workloads.common import require_local_size
from gpgpu.workloads.spec import Cell, Traffic

TREE_VARIANTS = ("blelloch-local", "subgroup", "decoupled-lookback")  # a block per work-group


@dataclass(frozen=True)
class Plan:
    local_size: int
    items: int
    block: int  # elements a work-group scans (tree variants) or a work-item (chunked)
    levels: tuple[int, ...]  # values scanned at each level: n, then its block sums, ... (<= block on top)
    serial_chain: int
    own_traffic: Traffic

    @property
    def blocks(self) -> int:
        """Blocks (work-groups or chunks) of the first level."""
        return math.ceil(self.levels[0] / self.block)

    def launch_shape(self) -> dict:
        return {"local_size": self.local_size, "items_per_thread": self.items, "block": self.block,
                "levels": list(self.levels), "blocks": self.blocks}


def plan(cell: Cell) -> Plan:
    p, variant = cell.p, cell.variant
    n, ls, items = p["n"], p["local_size"], p["items_per_thread"]
    if variant in TREE_VARIANTS and ls & (ls - 1):
        raise Skip(f"{variant} builds its tree over a power-of-two group: local_size={ls} is not one")
    block = ls * items if variant in TREE_VARIANTS else items
    levels = [n]
    if variant != "decoupled-lookback":  # one pass: the look-back replaces the upper levels
        while levels[-1] > block:
            levels.append(math.ceil(levels[-1] / block))
    tree = 2 * math.ceil(math.log2(ls)) if variant in TREE_VARIANTS else 0
    if variant == "decoupled-lookback":
        # in-thread run, the group's tree, the block's prefix, then one add per block before it
        chain = items + tree + 2 + math.ceil(n / block)
    elif variant == "chunked":
        chain = len(levels) * (2 * items + 1) + 2  # chunk sums, then each level's scan from its offset
    else:
        chain = len(levels) * (items + tree + 2)
    return Plan(ls, items, block, tuple(levels), chain, own_traffic(variant, levels, block))


def own_traffic(variant: str, levels: list[int], block: int) -> Traffic:
    """Bytes the variant moves: the single pass reads and writes each value once; the three-phase
    scans write the output twice (scan, then offsets added) and read it back once; chunked reads
    the input twice. Upper levels add their (small) sums."""
    n = levels[0]
    upper = 4 * sum(levels[1:])
    if variant == "decoupled-lookback":
        return Traffic(4 * n, 4 * n, n, kind="copy")
    if variant == "chunked":
        return Traffic(8 * n + 2 * upper, 4 * n + 2 * upper, n, kind="copy")
    return Traffic(8 * n + 2 * upper, 8 * n + 2 * upper, 2 * n, kind="copy")


def local_bytes(cell: Cell, pl: Plan) -> int:
    """Local memory of a tree variant's work-group: the padded block tile and the group's tree."""
    if cell.variant not in TREE_VARIANTS:
        return 0
    return 4 * (pl.block + pl.block // 32 + pl.local_size + 4)


def check_launch(cell: Cell, pl: Plan, max_group: int | None, local_limit: int | None, what: str) -> int:
    """Skips a launch the device cannot take; returns the local memory it needs."""
    require_local_size(pl.local_size, max_group, what)
    need = local_bytes(cell, pl)
    if local_limit is not None and need > local_limit:
        raise Skip(f"{cell.variant} needs {need} bytes of local memory for local_size={pl.local_size} x "
                   f"items_per_thread={pl.items}; the device has {local_limit}")
    return need


def defines(cell: Cell, pl: Plan, use_subgroups: int = 0) -> dict[str, int]:
    return {"DATA_UINT": int(cell.p["data"] == "integer"), "LOCAL_SIZE": pl.local_size, "ITEMS": pl.items,
            "BLOCK_ELEMENTS": pl.local_size * pl.items, "USE_SUBGROUPS": use_subgroups}
