"""Host side of the gemm kernels (kernels/gemm/gemm.cl, gemm_core.comp): the launch geometry of one
call out = act(X @ W^T + b), X (M, K), W (N, K), in the kernels' own terms, the defines that select
it, the device limits it must meet and, for a driver that ends long shader loops (llvmpipe), the
k-chunks one dispatch sums. gemm's own geometry (gpgpu/workloads/gemm/geometry.py) builds on it,
and so do the workloads that include the kernels as building blocks (conv2d-layer's im2col and
implicit GEMMs, mlp's layers), which may not import gemm itself: the kernels and this module are
the contract.

Ownership: work-group (gx_id, gy_id) computes out[m0 : m0 + TM, n0 : n0 + TN] with m0 = gy_id TM,
n0 = gx_id TN; its work-items form a GX x GY grid (GX = TN / C along n, GY = TM / R along m), each
owning an R x C register block: rows m0 + ty R + r and columns n0 + tx + c GX, so neighbouring
work-items are on neighbouring columns, which a GPU's coalescing and PoCL's vectorisation across
work-items both want. vec4 instead owns C contiguous columns, held as vectors of `lanes`. gemm.cl's
prefetch on a GPU (TilePlan.opencl), R and C multiples of 4, owns them in runs of 4 (QUAD): rows
m0 + 4 ty + j + 4 GY q, columns n0 + 4 tx + j + 4 GX q, j < 4, read from the slabs as float4s. naive:
one output per work-item, a TN x TM work-group, nothing staged (tk = 0). dot (gemm's dot-blocked):
nothing staged either (tk = 0); work-item (x, y) of the whole grid owns rows y R + r and the C
contiguous columns x C + c, each output a dot product whose rows of X and W it reads along k as
vectors of `lanes`."""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

from gpgpu.errors import Skip
from gpgpu.workloads.common import require_local_size

ACTIVATION_CODES = {"none": 0, "relu": 1, "gelu": 2}
GELU_C = math.sqrt(2.0 / math.pi)  # GELU's tanh form: 0.5 x (1 + tanh(GELU_C (x + GELU_CUBIC x^3)))
GELU_CUBIC = 0.044715
VECTOR_WIDTHS = (4, 8, 16)
FLOAT = 4
STORAGE_BYTES = {"fp32": 4, "fp16": 2}  # bytes an element of X and W takes in memory


def float_literal(value: float, suffix: str = "f") -> str:
    """A float32 constant as a literal that parses back to the same float32 (9 significant digits)."""
    text = f"{value:.9g}"
    return (text if "." in text or "e" in text else text + ".0") + suffix


def parse_tile(text: str) -> tuple[int, int, int]:
    tm, tn, tk = (int(v) for v in text.split("x"))
    return tm, tn, tk


def parse_block(text: str) -> tuple[int, int]:
    r, c = (int(v) for v in text.split("x"))
    return r, c


def invalid_vector(lanes: int) -> str | None:
    """Why a vector of `lanes` floats does not exist in the kernels' types (None: it does)."""
    if lanes not in VECTOR_WIDTHS:
        return f"vector={lanes}: the vector types have {', '.join(map(str, VECTOR_WIDTHS))} lanes"
    return None


def invalid_tiles(tile: str, block: str, vector: int | None) -> str | None:
    """Why a tile / register block / vector combination cannot be built (None: it can): the block
    must divide the tile and leave at least two work-items, vectors must divide its columns and
    whole float4s the slab depth."""
    tm, tn, tk = parse_tile(tile)
    r, c = parse_block(block)
    if tm % r or tn % c:
        return f"block={block} does not divide tile={tile} (R must divide TM, C divide TN)"
    if (tm // r) * (tn // c) < 2:
        return f"block={block} leaves tile={tile} a single work-item: nothing is shared"
    if vector is not None:
        if reason := invalid_vector(vector):
            return reason
        if c % vector or tk % 4:
            return (f"vector loads need C={c} of block={block} a multiple of vector={vector} "
                    f"and TK={tk} of tile={tile} a multiple of 4")
    return None


@dataclass(frozen=True)
class TilePlan:
    m: int
    n: int
    k: int
    activation: str
    tm: int  # output tile of a work-group (naive: its group shape)
    tn: int
    tk: int  # k-depth of a staged slab (0: naive)
    r: int = 1
    c: int = 1
    lanes: int = 1  # vec4: lanes of the vector type (1: scalar accumulators)
    buffers: int = 1  # local slabs per operand: 2 double-buffers them (gemm's prefetch)
    fused: bool = True  # bias and activation in the store (False: gemm_epilogue's second pass)
    storage: str = "fp32"  # how X and W are stored (fp16: halves, converted on load; slabs stay float)
    dot: bool = False  # dot-blocked: R x C dot products per work-item, rows read along k as vectors
    staged: bool = False  # gemm.cl's prefetch stages the next slab in registers (GPUs: see opencl())
    pad: int = 0  # floats after each k-row of a local slab (the staged prefetch's)

    @property
    def kernel(self) -> str:
        """Which kernel of gemm.cl / gemm_core.comp the plan runs: naive, dot or tiled."""
        return "dot" if self.dot else "naive" if self.tk == 0 else "tiled"

    @property
    def vec4(self) -> bool:
        return self.lanes > 1

    @property
    def half(self) -> bool:
        return self.storage == "fp16"

    @property
    def element(self) -> int:
        """Bytes of one stored element of X and W."""
        return STORAGE_BYTES[self.storage]

    @property
    def gx(self) -> int:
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
        gn, gm = self.groups
        return gn * self.gx, gm * self.gy

    @property
    def local_bytes(self) -> int:
        return FLOAT * self.buffers * (self.tm + self.tn + 2 * self.pad) * self.tk

    def opencl(self, gpu: bool) -> "TilePlan":
        """The plan as gemm.cl runs it on this kind of device. On a GPU its prefetch (two scalar
        slabs) stages the next slab in registers and pads each slab k-row by 4 floats, so the
        transposing writes of consecutive work-items fall 4 banks apart instead of into one: on
        the H200 at 4096^3, 4.79 ms where loads straight into local memory took 5.83. On a CPU
        the direct loads stay: PoCL ran the staged form up to 19x slower."""
        if gpu and self.buffers == 2 and not self.vec4:
            return replace(self, staged=True, pad=4)
        return self

    def shape(self) -> dict:
        return {"tile": f"{self.tm}x{self.tn}x{self.tk}", "block": f"{self.r}x{self.c}", "vector": self.lanes,
                "group": f"{self.gx}x{self.gy}", "groups": list(self.groups), "m": self.m, "n": self.n, "k": self.k}

    def defines(self, suffix: str = "f") -> dict[str, object]:
        """gemm.cl's / gemm_core.comp's defines for this call (suffix: a float literal's, "f" in
        OpenCL C, none in GLSL)."""
        return {"KERNEL_NAIVE": int(self.kernel == "naive"), "KERNEL_DOT": int(self.dot),
                "TM": self.tm, "TN": self.tn, "TK": max(self.tk, 1),
                "WR": self.r, "WC": self.c, "GX": self.gx, "GY": self.gy, "VEC4": int(self.vec4),
                "VW": max(self.lanes, 1), "BUFFERS": self.buffers, "STAGED": int(self.staged), "PAD": self.pad,
                "FUSED": int(self.fused),
                "HALF_STORAGE": int(self.half), "ACTIVATION": ACTIVATION_CODES[self.activation],
                "GELU_C": float_literal(GELU_C, suffix), "GELU_CUBIC": float_literal(GELU_CUBIC, suffix)}

    def check_launch(self, max_group: int | None, max_sizes: list[int] | None, local_limit: int | None,
                     what: str) -> None:
        """Skips a launch the device cannot take: the work-group's size and shape, its local slabs."""
        require_local_size(self.local_size, max_group, what)
        if max_sizes and (self.gx > max_sizes[0] or self.gy > max_sizes[1]):
            raise Skip(f"a {self.gx}x{self.gy} work-group exceeds the per-dimension limits {max_sizes[:2]}")
        if local_limit is not None and self.local_bytes > local_limit:
            raise Skip(f"tile={self.tm}x{self.tn}x{self.tk} needs {self.local_bytes} bytes of local memory "
                       f"({self.buffers} x (TM + TN) x TK floats); the device has {local_limit}")

    def loop_iterations(self, k_length: int) -> int:
        """Loop trips of one invocation summing `k_length` columns, counted as llvmpipe counts them
        against its limit (every trip of every loop, the failing test included, nested loops
        together), as if no loop were unrolled: an upper bound."""
        if self.dot:  # k / lanes vector trips, then per output its lanes and k tail (< lanes)
            return math.ceil(k_length / self.lanes) + 2 + self.r * (self.c + 1) * (2 * self.lanes + 1)
        if self.tk == 0:
            return k_length + 2
        return math.ceil(k_length / self.tk) * self._slab_trips() + 2 + self.r * (self.c + 1)

    def _slab_trips(self) -> int:
        slab = lambda rows: math.ceil(rows * self.tk / self.local_size) + 1  # noqa: E731
        per_k = 1 + (self.r + 1) + (self.c + 1) + self.r * (self.c + 1) + 1
        return slab(self.tm) + slab(self.tn) + self.tk * per_k + 1

    def k_chunks(self, loop_limit: int | None) -> list[tuple[int, int]]:
        """Ranges of k [begin, end) each dispatch sums: all of k where loops are not limited; else
        the longest whole number of slabs whose loops stay within half the limit (partial sums
        carried between dispatches in out, in float32: the same additions in the same order as one
        pass; dot sums each chunk's lanes into the carried sum, the same additions in another order,
        inside the same bound)."""
        if not loop_limit:
            return [(0, self.k)]
        budget = loop_limit // 2  # a margin: the count is the driver's as measured
        if self.dot:  # whole vectors per chunk, so every chunk but the last reads no k tail
            tail = 2 + self.r * (self.c + 1) * (2 * self.lanes + 1)
            longest = self.lanes * max(1, budget - tail)
        elif self.tk == 0:
            longest = max(1, budget - 2)
        else:
            longest = self.tk * max(1, (budget - 2 - self.r * (self.c + 1)) // self._slab_trips())
        return [(begin, min(begin + longest, self.k)) for begin in range(0, self.k, longest)]


def tiled(m: int, n: int, k: int, activation: str, tile: str, block: str, lanes: int | None) -> TilePlan:
    """The plan of a tiled call (lanes None: scalar accumulators, the blocked-2d kernel); an
    impossible combination is a Skip with its reason."""
    reason = invalid_tiles(tile, block, lanes)
    if reason:
        raise Skip(reason)
    tm, tn, tk = parse_tile(tile)
    r, c = parse_block(block)
    return TilePlan(m, n, k, activation, tm, tn, tk, r, c, lanes or 1)


def naive(m: int, n: int, k: int, activation: str, gx: int, gy: int) -> TilePlan:
    return TilePlan(m, n, k, activation, tm=gy, tn=gx, tk=0)
