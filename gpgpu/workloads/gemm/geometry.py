"""gemm's launch geometry: the variant's plan on shared/gemm_tiles.TilePlan (the geometry every
user of the gemm kernels shares: ownership, slabs, defines, device limits, llvmpipe's k-chunks),
the launch combinations that cannot exist (checked before anything is built) and each variant's
own traffic."""

from __future__ import annotations

from dataclasses import dataclass

from gpgpu.errors import Skip
from gpgpu.workloads.common import parse_group
from gpgpu.workloads.gemm import EPILOGUE_FLOPS, parse_tile, parse_work
from gpgpu.workloads.shared.gemm_tiles import FLOAT, TilePlan, invalid_vector
from gpgpu.workloads.spec import Cell, Traffic

LARGEST_INDEX = 2**31 - 1  # the kernels index with 32-bit integers


@dataclass(frozen=True)
class Plan(TilePlan):
    """A gemm cell's TilePlan and the variant it was planned for."""

    variant: str = ""

    def launch_shape(self) -> dict:
        return {"tile": f"{self.tm}x{self.tn}x{self.tk}", "block": f"{self.r}x{self.c}",
                "group": f"{self.gx}x{self.gy}", "vector": self.lanes, "groups": list(self.groups),
                "local_size": self.local_size, "local_bytes": self.local_bytes,
                "epilogue": "fused" if self.fused else "separate", "storage": self.storage,
                "flops": compulsory_flops(self)}


def compulsory_flops(pl: Plan) -> int:
    return 2 * pl.m * pl.n * pl.k + EPILOGUE_FLOPS[pl.activation] * pl.m * pl.n


def invalid_launch(variant: str, params: dict) -> str | None:
    """Why this combination of launch axes cannot be built (None: it can), from the axes alone,
    whatever the device: work per item must divide the tile, vector loads need whole float4s.
    (Device limits, such as local memory and the work-group size, are checked at setup.)"""
    if variant in ("naive", "simt-naive", "library"):
        return None
    if variant == "simt-tiled":
        return None
    if variant == "dot-blocked":
        return invalid_vector(params["vector"])
    tm, tn, tk = parse_tile(params["tile"])
    if variant == "blocked-1d":
        items = params["items"]
        if tm % items:
            return f"items={items} does not divide the tile's TM={tm} rows (tile={params['tile']})"
    if variant in ("blocked-2d", "vec4", "prefetch"):
        r, c = parse_work(params["block"])
        if tm % r or tn % c:
            return f"block={params['block']} does not divide tile={params['tile']} (R must divide TM, C divide TN)"
        if (tm // r) * (tn // c) < 2:
            return f"block={params['block']} leaves tile={params['tile']} a single work-item: nothing is shared"
    if variant == "vec4":
        r, c = parse_work(params["block"])
        lanes = params["vector"]
        if reason := invalid_vector(lanes):
            return reason
        if c % lanes or tk % 4:
            return (f"vec4 reads whole vectors: C={c} of block={params['block']} must be a multiple of vector={lanes} "
                    f"and TK={tk} of tile={params['tile']} a multiple of 4")
    return None


def plan(cell: Cell) -> Plan:
    """The cell's launch geometry; a combination invalid_launch rejects is a Skip with its reason."""
    p, variant = cell.p, cell.variant
    reason = invalid_launch(variant, p)
    if reason:
        raise Skip(reason)
    m, n, k = p["m"], p["n"], p["depth"]
    if max(m * k, n * k, m * n) > LARGEST_INDEX:
        raise Skip(f"{m}x{n}x{k}: a matrix of more than 2^31 elements overflows the kernels' 32-bit indices")
    fused = p.get("epilogue", "fused") == "fused"
    common = dict(variant=variant, m=m, n=n, k=k, activation=p["activation"], fused=fused,
                  storage=p.get("storage", "fp32"))
    if variant in ("naive", "simt-naive"):
        gx, gy = parse_group(p["group"]) if "group" in p else (1, 1)
        return Plan(**common, tm=gy, tn=gx, tk=0)
    if variant == "simt-tiled":
        r, c = parse_work(p["block"])
        return Plan(**common, tm=r, tn=c, tk=0, r=r, c=c)
    if variant == "dot-blocked":
        gx, gy = parse_group(p["group"])
        r, c = parse_work(p["block"])
        return Plan(**common, tm=gy * r, tn=gx * c, tk=0, r=r, c=c, lanes=p["vector"], dot=True)
    tm, tn, tk = parse_tile(p["tile"])
    if variant in ("tiled-local", "tile-api", "tile-prefetch"):
        r, c = 1, 1
    elif variant == "blocked-1d":
        r, c = p["items"], 1
    else:
        r, c = parse_work(p["block"])
    return Plan(**common, tm=tm, tn=tn, tk=tk, r=r, c=c, buffers=2 if variant == "prefetch" else 1,
                lanes=p["vector"] if variant == "vec4" else 1)


def own_traffic(pl: Plan) -> Traffic:
    """Global bytes the variant moves: every output reads a row of X and of W (naive: 2 K floats per
    output, from the caches mostly); a tiled work-group reads its TM rows of X and TN rows of W once,
    so X is read once per column of tiles and W once per row of them; a register block of R x C
    outputs reads R rows and C rows (X and W at their storage's element size; dot-blocked shares
    nothing within its group: X is read once per column of blocks, W once per row of them). A
    separate epilogue reads out back and writes it again."""
    gx, gy = pl.groups
    if pl.dot:
        gx, gy = -(-pl.n // pl.c), -(-pl.m // pl.r)
    read = pl.element * (pl.m * pl.k * gx + pl.n * pl.k * gy) + FLOAT * pl.n
    written = FLOAT * pl.m * pl.n
    if not pl.fused:
        read += FLOAT * (pl.m * pl.n + pl.n)
        written += FLOAT * pl.m * pl.n
    return Traffic(read, written, compulsory_flops(pl), kind="fma")
