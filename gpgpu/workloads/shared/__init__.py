"""Pieces several workloads share (not a workload: no WORKLOAD, so the registry skips it).

uniform_grid: the uniform grid's build, a stable counting sort of particle indices by linear cell
id (order and cell_start), host side per backend (uniform_grid_opencl, uniform_grid_glsl,
uniform_grid_warp); the device code is kernels/shared/uniform_grid.{cl,comp} and
uniform_grid_warp.py. particles and sph use it. Any workload may import gpgpu.workloads.shared;
shared imports no workload (tests/test_layout.py)."""

from __future__ import annotations

import math

SCAN_LOCAL = 256  # work-group of the counting sort's scan (a power of two)
SCAN_ITEMS = 16  # values per work-item of a scan block (fewer tree levels per value: PoCL runs each level as a loop)
SCAN_BLOCK = SCAN_LOCAL * SCAN_ITEMS


def scan_levels(cells: int) -> tuple[int, ...]:
    """Values scanned at each level of the counting sort's exclusive scan: the cell counts plus one
    (its last offset is n), then each level's block sums, down to one block."""
    levels = [cells + 1]
    while levels[-1] > SCAN_BLOCK:
        levels.append(math.ceil(levels[-1] / SCAN_BLOCK))
    return tuple(levels)


def scan_defines() -> dict[str, int]:
    return {"SCAN_LOCAL": SCAN_LOCAL, "SCAN_ITEMS": SCAN_ITEMS}


def build_bytes(n: int, cells: int) -> int:
    """Bytes the build moves (a model for own_traffic): positions read once (float4), cell id and
    slot written and read, the counters and the scan's levels, the scatter and the rank."""
    return 16 * n + 4 * 2 * n * 2 + 4 * 2 * sum(scan_levels(cells)) + 4 * 3 * n

