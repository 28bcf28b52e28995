"""Launch geometry every gemm implementation shares, so the three languages do the same work: the
work-group's output tile, the outputs each work-item owns, the local slabs staged per barrier,
the launch combinations that cannot exist (checked before anything is built), each variant's own
traffic, and (for a driver that ends long shader loops, llvmpipe) the k-chunks one dispatch sums.

Ownership (every kernel): work-group (gx_id, gy_id) computes out[m0 : m0 + TM, n0 : n0 + TN] with
m0 = gy_id TM, n0 = gx_id TN; its work-items form a GX x GY grid (GX = TN / C along n, GY = TM / R
along m). Work-item (tx, ty) owns rows m0 + ty R + r (r < R) and columns n0 + tx + c GX (c < C):
neighbouring work-items on neighbouring columns, which is what a GPU's coalescing and PoCL's
vectorisation across work-items both want. vec4 instead owns columns n0 + tx C + c (C contiguous
columns, one float4 read from local memory per 4 of them)."""

from __future__ import annotations

import math
from dataclasses import dataclass

from gpgpu.errors import Skip
from gpgpu.workloads.common import parse_group, require_local_size
from gpgpu.workloads.gemm import EPILOGUE_FLOPS, GELU_C, GELU_CUBIC, STORAGE_BYTES, parse_tile, parse_work
from gpgpu.workloads.spec import Cell, Traffic

ACTIVATION_CODES = {"none": 0, "relu": 1, "gelu": 2}
VECTOR_WIDTHS = (4, 8, 16)
LARGEST_INDEX = 2**31 - 1  # the kernels index with 32-bit integers
FLOAT = 4


@dataclass(frozen=True)
class Plan:
    variant: str
    m: int
    n: int
    k: int
    activation: str
    fused: bool
    tm: int  # output tile of a work-group (naive: its group shape)
    tn: int
    tk: int  # k-depth of the staged slabs (0: naive, nothing staged)
    r: int  # outputs per work-item along m
    c: int  # outputs per work-item along n
    buffers: int  # local slabs per operand: 2 double-buffers (prefetch)
    vec4: bool
    lanes: int = 1  # vec4: lanes of the vector type holding a work-item's columns
    storage: str = "fp32"  # how X and W are stored (fp16: half, converted on load; slabs stay float)

    @property
    def half(self) -> bool:
        return self.storage == "fp16"

    @property
    def element(self) -> int:
        """Bytes of one stored element of X and W."""
        return STORAGE_BYTES[self.storage]

    @property
    def gx(self) -> int:
        """Work-items of a group along n."""
        return self.tn // self.c

    @property
    def gy(self) -> int:
        return self.tm // self.r

    @property
    def local_size(self) -> int:
        return self.gx * self.gy

    @property
    def groups(self) -> tuple[int, int]:
        """Work-groups along n and along m."""
        return math.ceil(self.n / self.tn), math.ceil(self.m / self.tm)

    @property
    def global_size(self) -> tuple[int, int]:
        gx, gy = self.groups
        return gx * self.gx, gy * self.gy

    @property
    def local_bytes(self) -> int:
        return FLOAT * self.buffers * (self.tm + self.tn) * self.tk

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
        if lanes not in VECTOR_WIDTHS:
            return f"vector={lanes}: the vector types have {', '.join(map(str, VECTOR_WIDTHS))} lanes"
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
        return Plan(**common, tm=gy, tn=gx, tk=0, r=1, c=1, buffers=1, vec4=False)
    if variant == "simt-tiled":
        r, c = parse_work(p["block"])
        return Plan(**common, tm=r, tn=c, tk=0, r=r, c=c, buffers=1, vec4=False)
    tm, tn, tk = parse_tile(p["tile"])
    if variant in ("tiled-local", "tile-api"):
        r, c = 1, 1
    elif variant == "blocked-1d":
        r, c = p["items"], 1
    else:
        r, c = parse_work(p["block"])
    vec4 = variant == "vec4"
    return Plan(**common, tm=tm, tn=tn, tk=tk, r=r, c=c, buffers=2 if variant == "prefetch" else 1,
                vec4=vec4, lanes=p["vector"] if vec4 else 1)


def own_traffic(pl: Plan) -> Traffic:
    """Global bytes the variant moves: every output reads a row of X and of W (naive: 2 K floats per
    output, from the caches mostly); a tiled work-group reads its TM rows of X and TN rows of W once,
    so X is read once per column of tiles and W once per row of them; a register block of R x C
    outputs reads R rows and C rows (X and W at their storage's element size). A separate epilogue
    reads out back and writes it again."""
    gx, gy = pl.groups
    read = pl.element * (pl.m * pl.k * gx + pl.n * pl.k * gy) + FLOAT * pl.n
    written = FLOAT * pl.m * pl.n
    if not pl.fused:
        read += FLOAT * (pl.m * pl.n + pl.n)
        written += FLOAT * pl.m * pl.n
    return Traffic(read, written, compulsory_flops(pl), kind="fma")


def check_launch(pl: Plan, max_group: int | None, max_sizes: list[int] | None, local_limit: int | None,
                 what: str) -> None:
    """Skips a launch the device cannot take: the work-group's size and shape, its local slabs."""
    require_local_size(pl.local_size, max_group, what)
    if max_sizes and (pl.gx > max_sizes[0] or pl.gy > max_sizes[1]):
        raise Skip(f"a {pl.gx}x{pl.gy} work-group exceeds the per-dimension limits {max_sizes[:2]}")
    if local_limit is not None and pl.local_bytes > local_limit:
        raise Skip(f"tile={pl.tm}x{pl.tn}x{pl.tk} needs {pl.local_bytes} bytes of local memory "
                   f"({pl.buffers} x (TM + TN) x TK floats); the device has {local_limit}")


def float_literal(value: float, suffix: str = "f") -> str:
    """A float32 constant as a literal that parses back to the same float32 (9 significant digits)."""
    text = f"{value:.9g}"
    return (text if "." in text or "e" in text else text + ".0") + suffix


def defines(pl: Plan, suffix: str = "f") -> dict[str, object]:
    return {"KERNEL_NAIVE": int(pl.tk == 0), "TM": pl.tm, "TN": pl.tn, "TK": max(pl.tk, 1), "WR": pl.r, "WC": pl.c,
            "GX": pl.gx, "GY": pl.gy, "VEC4": int(pl.vec4), "VW": pl.lanes, "BUFFERS": pl.buffers,
            "FUSED": int(pl.fused), "HALF_STORAGE": int(pl.half),
            "ACTIVATION": ACTIVATION_CODES[pl.activation], "GELU_C": float_literal(GELU_C, suffix),
            "GELU_CUBIC": float_literal(GELU_CUBIC, suffix)}


def tile_trips(pl: Plan) -> int:
    """Loop trips of one staged slab (its two cooperative loads and the multiply-adds)."""
    slab = lambda rows: math.ceil(rows * pl.tk / pl.local_size) + 1  # noqa: E731
    per_k = 1 + (pl.r + 1) + (pl.c + 1) + pl.r * (pl.c + 1) + 1
    return slab(pl.tm) + slab(pl.tn) + pl.tk * per_k + 1


def loop_iterations(pl: Plan, k_length: int) -> int:
    """Loop trips one invocation makes summing `k_length` columns, counted the way Mesa's llvmpipe
    counts them against its limit (every trip of every loop, the failing test included, nested
    loops together), as if no loop were unrolled: an upper bound."""
    if pl.tk == 0:
        return k_length + 2
    return math.ceil(k_length / pl.tk) * tile_trips(pl) + 2 + pl.r * (pl.c + 1)


def k_chunks(pl: Plan, loop_limit: int | None) -> list[tuple[int, int]]:
    """Ranges of k [begin, end) each dispatch sums: all of k where loops are not limited; else the
    longest whole number of slabs whose loops stay within half the limit (partial sums carried
    between dispatches in out, in float32: the same additions in the same order as one pass)."""
    if not loop_limit:
        return [(0, pl.k)]
    budget = loop_limit // 2  # a margin: the count is the driver's as measured, not as documented
    if pl.tk == 0:
        longest = max(1, budget - 2)
    else:
        longest = pl.tk * max(1, (budget - 2 - pl.r * (pl.c + 1)) // tile_trips(pl))
    return [(begin, min(begin + longest, pl.k)) for begin in range(0, pl.k, longest)]
