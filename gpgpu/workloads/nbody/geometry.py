"""Launch geometry every nbody implementation shares, so the three languages do the same work: the
bodies a work-group integrates, the tile staged per barrier, the unroll of the tile loop, the
serial chain the check allows, each variant's own traffic, and (for a driver that ends long shader
loops, llvmpipe) the j-chunks one dispatch gathers."""

from __future__ import annotations

import math
from dataclasses import dataclass

from gpgpu.errors import Skip
from gpgpu.workloads.common import require_local_size
from gpgpu.workloads.nbody import DT, EPS2, FLOPS_PER_INTERACTION
from gpgpu.workloads.spec import Cell, Traffic

VECTOR_WIDTHS = (1, 2, 4, 8, 16)  # bodies per work-item: a scalar or an OpenCL vector width
UNROLLS = (1, 2, 4, 8, 16, 32)  # the kernels repeat the interaction by doubling macros
FLOAT4 = 16  # bytes of one body (position and mass, or velocity)


@dataclass(frozen=True)
class Plan:
    n: int
    local_size: int
    bodies: int  # bodies per work-item (the vector width)
    unroll: int  # interactions per inner trip; 0: the plain tile loop, unrolled as the compiler likes
    tile: int  # bodies staged in local memory per barrier (0: naive, no tile)
    rsqrt: str
    serial_chain: int
    own_traffic: Traffic

    @property
    def block(self) -> int:
        """Bodies one work-group integrates."""
        return self.local_size * self.bodies

    @property
    def groups(self) -> int:
        return math.ceil(self.n / self.block)

    @property
    def work_items(self) -> int:
        return self.groups * self.local_size

    def launch_shape(self) -> dict:
        return {"local_size": self.local_size, "bodies_per_item": self.bodies, "unroll": self.unroll,
                "tile": self.tile, "groups": self.groups, "rsqrt": self.rsqrt,
                "interactions": self.n * self.n}


def plan(cell: Cell) -> Plan:
    p, variant = cell.p, cell.variant
    n, ls = p["n"], p["local_size"]
    bodies, unroll, tile = 1, 0, ls
    if variant == "naive":
        tile = 0
    elif variant == "tiled-unrolled":
        bodies, unroll = p["bodies_per_item"], p["unroll"]
        if bodies not in VECTOR_WIDTHS:
            raise Skip(f"bodies_per_item={bodies}: a work-item holds its bodies in one vector of "
                       f"{', '.join(map(str, VECTOR_WIDTHS))} lanes")
        if unroll not in UNROLLS:
            raise Skip(f"unroll={unroll}: the kernels unroll by doubling, so it takes {', '.join(map(str, UNROLLS))}")
        if ls % unroll:
            raise Skip(f"unroll={unroll} does not divide the tile of local_size={ls} bodies")
    return Plan(n, ls, bodies, unroll, tile, p["rsqrt"], n, own_traffic(variant, n, ls, bodies))


def own_traffic(variant: str, n: int, local_size: int, bodies: int) -> Traffic:
    """Global bytes the variant moves: naive reads every position once per body (16 n^2, from the
    caches mostly); the tiled variants read every position once per work-group; all read their own
    position twice and velocity once and write both."""
    flops = FLOPS_PER_INTERACTION * n * n
    if variant == "naive":
        gathered = FLOAT4 * n * n
    else:
        gathered = FLOAT4 * n * math.ceil(n / (local_size * bodies))
    return Traffic(gathered + 3 * FLOAT4 * n, 2 * FLOAT4 * n, flops, kind="fma")


def check_launch(pl: Plan, max_group: int | None, local_limit: int | None, what: str) -> int:
    """Skips a launch the device cannot take; returns the local memory the tile needs."""
    require_local_size(pl.local_size, max_group, what)
    need = FLOAT4 * pl.tile
    if local_limit is not None and need > local_limit:
        raise Skip(f"a tile of {pl.tile} bodies needs {need} bytes of local memory; the device has {local_limit}")
    return need


def float_literal(value: float, suffix: str = "f") -> str:
    """A float32 constant as a literal that parses back to the same float32 (9 significant digits)."""
    text = f"{value:.9g}"
    return (text if "." in text or "e" in text else text + ".0") + suffix


def defines(pl: Plan, suffix: str = "f") -> dict[str, object]:
    return {"KERNEL_NAIVE": int(pl.tile == 0), "LOCAL_SIZE": pl.local_size, "BODIES": pl.bodies, "UNROLL": pl.unroll,
            "RSQRT_NEWTON": int(pl.rsqrt == "newton"), "SOFTENING2": float_literal(EPS2, suffix),
            "DT": float_literal(DT, suffix)}


def loop_iterations(pl: Plan, bodies_gathered: int) -> int:
    """Loop trips one invocation makes gathering `bodies_gathered` sources, counted the way Mesa's
    llvmpipe counts them against its limit: every trip of every loop, the failing test included,
    nested loops together (measured: 2 x 32767 nested trips stop at 65535)."""
    if pl.tile == 0:
        return bodies_gathered + 2
    inner = pl.tile // (pl.unroll or 1)
    return math.ceil(bodies_gathered / pl.tile) * (inner + 2) + 2


def j_chunks(pl: Plan, loop_limit: int | None) -> list[tuple[int, int]]:
    """Ranges of source bodies [begin, end) each dispatch gathers: one range where loops are not
    limited; else the longest whole number of tiles a dispatch may loop over (partial
    accelerations carried between dispatches in float32, the same additions in the same order)."""
    if not loop_limit:
        return [(0, pl.n)]
    budget = loop_limit // 2  # a margin: the count above is the driver's as measured, not as documented
    if pl.tile == 0:
        longest = max(1, budget - 2)
    else:
        longest = pl.tile * max(1, (budget - 2) // (pl.tile // (pl.unroll or 1) + 2))
    return [(begin, min(begin + longest, pl.n)) for begin in range(0, pl.n, longest)]
