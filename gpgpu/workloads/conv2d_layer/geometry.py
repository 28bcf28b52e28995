"""Launch geometry every conv2d-layer implementation shares, so the three languages do the same work:
the layer's shape as kernel defines, the direct kernel's grid, the GEMM view (M = N H W pixels x
N' = K filters, depth C R R) handed to gemm's tiled kernels through gpgpu/workloads/shared/gemm_tiles,
the combinations that cannot exist, each variant's own traffic and its loop trips (llvmpipe).

direct: work-item (x, y, z) computes pixel (y, x) of image z / F_blocks for the filters
f0 .. f0 + per_item - 1, f0 = (z % F_blocks) per_item: neighbouring work-items on neighbouring
pixels of one row (a GPU's coalescing, PoCL's vectorisation across work-items), each input value
loaded once for all its filters, the weights of those filters from global memory (cached)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from gpgpu.errors import Skip
from gpgpu.workloads.common import parse_group, require_local_size
from gpgpu.workloads.shared import gemm_tiles
from gpgpu.workloads.shared.gemm_tiles import TilePlan
from gpgpu.workloads.spec import Cell, Traffic

LARGEST_INDEX = 2**31 - 1  # the kernels index with 32-bit integers
ACTIVATION_CODES = {"none": 0, "relu": 1}
KERNEL_DIRECT, KERNEL_IM2COL, KERNEL_GEMM = 0, 1, 2  # CONV_KERNEL: the entry a program is
IM2COL_GROUP = 64  # work-items along the taps of the im2col kernel
FLOAT = 4


@dataclass(frozen=True)
class Shape:
    n: int
    c: int
    k: int
    h: int
    w: int
    r: int
    nhwc: bool
    activation: str

    @property
    def pad(self) -> int:
        return self.r // 2

    @property
    def pixels(self) -> int:
        """M of the GEMM view: output pixels of the whole batch."""
        return self.n * self.h * self.w

    @property
    def taps(self) -> int:
        """The GEMM depth C R R."""
        return self.c * self.r * self.r

    def defines(self) -> dict[str, int]:
        """The layer's shape as compile-time constants (the index arithmetic divides by them)."""
        return {"LAYOUT_NHWC": int(self.nhwc), "CONV_C": self.c, "CONV_K": self.k, "CONV_H": self.h,
                "CONV_W": self.w, "KS": self.r, "PAD": self.pad, "PLANE": self.h * self.w,
                "ACTIVATION": ACTIVATION_CODES[self.activation]}


def shape_of(p: dict) -> Shape:
    s = Shape(p["batch"], p["channels"], p["filters"], p["height"], p["width"], p["kernel"],
              p["layout"] == "nhwc", p["activation"])
    largest = max(s.n * s.c * s.h * s.w, s.n * s.k * s.h * s.w, s.pixels * s.taps, s.k * s.taps)
    if largest > LARGEST_INDEX:
        raise Skip(f"{largest} elements in one buffer overflow the kernels' 32-bit indices")
    return s


def invalid_launch(variant: str, p: dict) -> str | None:
    """Why this combination of axes cannot exist on any device (None: it can)."""
    if p["kernel"] % 2 == 0:
        return f"kernel={p['kernel']}: same padding needs an odd filter side (a centre tap)"
    if variant in ("im2col", "implicit-gemm"):
        return gemm_tiles.invalid_tiles(p["tile"], p["block"], p["vector"])
    return None


@dataclass(frozen=True)
class DirectPlan:
    shape: Shape
    gx: int
    gy: int
    per_item: int

    @property
    def filter_blocks(self) -> int:
        return math.ceil(self.shape.k / self.per_item)

    @property
    def groups(self) -> tuple[int, int, int]:
        s = self.shape
        return math.ceil(s.w / self.gx), math.ceil(s.h / self.gy), s.n * self.filter_blocks

    @property
    def local_size(self) -> int:
        return self.gx * self.gy

    def defines(self) -> dict[str, int]:
        return {**self.shape.defines(), "CONV_KERNEL": KERNEL_DIRECT, "GX": self.gx, "GY": self.gy,
                "PER_ITEM": self.per_item, "FILTER_BLOCKS": self.filter_blocks}

    def loop_trips(self) -> int:
        """Loop trips of one invocation (both loop orders): C R R taps, their loop tests, the filters."""
        s = self.shape
        return s.c * (s.r + 1) * (s.r + 1) + (s.r + 1) ** 2 + 2 * (self.per_item + 1) * (s.c * s.r * s.r + 1)

    def own_traffic(self) -> Traffic:
        """Global loads as issued: every work-item reads its C R R input taps once and per_item
        weights for each (the caches serve most of them), and writes its outputs."""
        s = self.shape
        items = s.pixels * self.filter_blocks
        return Traffic(FLOAT * items * s.taps * (1 + self.per_item) + FLOAT * s.k, FLOAT * s.pixels * s.k,
                       2 * s.pixels * s.k * s.taps, kind="fma")

    def launch_shape(self) -> dict:
        return {"group": f"{self.gx}x{self.gy}", "per_item": self.per_item, "groups": list(self.groups),
                "local_size": self.local_size}


def direct_plan(cell: Cell, max_group: int | None, what: str) -> DirectPlan:
    s = shape_of(cell.p)
    gx, gy = parse_group(cell.p["group"])
    require_local_size(gx * gy, max_group, what)
    return DirectPlan(s, gx, gy, cell.p["per_item"])


def gemm_plan(cell: Cell, lanes: int | None) -> tuple[Shape, TilePlan]:
    """The GEMM view of the layer as one of gemm's tiled calls (lanes None: scalar accumulators)."""
    reason = invalid_launch(cell.variant, cell.p)
    if reason:
        raise Skip(reason)
    s = shape_of(cell.p)
    p = cell.p
    return s, gemm_tiles.tiled(s.pixels, s.k, s.taps, s.activation, p["tile"], p["block"], lanes)


def gemm_defines(s: Shape, pl: TilePlan, implicit: bool, suffix: str = "f") -> dict[str, object]:
    return {**pl.defines(suffix), **s.defines(), "CONV_KERNEL": KERNEL_GEMM, "IMPLICIT": int(implicit)}


def im2col_defines(s: Shape) -> dict[str, int]:
    return {**s.defines(), "CONV_KERNEL": KERNEL_IM2COL, "GX": IM2COL_GROUP, "GY": 1}


def gemm_traffic(s: Shape, pl: TilePlan, implicit: bool) -> Traffic:
    """im2col: the gather reads the input once per tap and writes the N H W x C R R buffer, which the
    GEMM reads once per column of tiles; implicit: the GEMM gathers the same per column of tiles.
    The weights are read once per row of tiles, the output written once."""
    gn, gm = pl.groups
    cols = FLOAT * s.pixels * s.taps
    read = cols * gn + FLOAT * s.k * s.taps * gm + FLOAT * s.k
    written = FLOAT * s.pixels * s.k
    if not implicit:
        read += cols
        written += cols
    return Traffic(read, written, 2 * s.pixels * s.k * s.taps, kind="fma")


def weights_matrix(weights, nhwc: bool):
    """The weights as the GEMM's W (K, C R R), taps in the order the layout's gather makes them:
    (c, r, s) for nchw, (r, s, c) for nhwc (consecutive taps on consecutive channels of a pixel)."""
    k = weights.shape[0]
    ordered = weights.transpose(0, 2, 3, 1) if nhwc else weights
    return np.ascontiguousarray(ordered.reshape(k, -1), dtype=np.float32)
