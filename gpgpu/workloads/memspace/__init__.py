"""`memspace`: the device's memory spaces compared, one read pattern per variant (issue 16, part 1).

Every kernel reads float32 values and writes one sum per work-item, so no compiler can drop a
load. The inputs are integers 0..255, and no work-item adds more than 65536 of them, so every
sum is an integer below 2^24: exact in float32 in any order. The check compares each work-item's
sum with its float64 value (geometry.expected_sums, closed forms over the same read pattern):
exactly, no tolerance.

`n` counts float32 reads per launch:
- global-coalesced / -strided / -random read n distinct elements of a global buffer, each once.
  They walk *positions* 0..P-1 (global-coalesced: vectors of vector_width elements, the last
  n % vector_width elements added by work-item 0): work-item gid takes positions gid, gid + G, gid + 2G, ...
  (walk=interleaved: neighbouring work-items on neighbouring positions, coalesced on GPUs) or
  one chunk gid * items .. (walk=contiguous: what a CPU work-item loop wants). Position p reads
  elements p * vector_width .. (coalesced); element (p mod m) * stride + p div m with m = ceil(n / stride)
  (strided: neighbouring positions are `stride` elements apart, and the walk still reads every
  element once, so sums and compulsory traffic are the coalesced ones; stride=1 is coalesced);
  or element perm[p] of a seeded permutation read from a global index buffer (random).
- local-banks, table-broadcast, table-divergent, private-array read a small table n times in
  all, `items_per_thread` reads per work-item: local memory at (lid * bank_stride + k) mod TILE
  (the bank-conflict sweep); table[k] (every work-item the same element: a broadcast) or
  table[(gid + k) mod TABLE_SIZE] (each work-item a different one) from constant memory or from
  global (`table`); a private array of array_size floats read at (gid + k) mod array_size.
- image-2d / buffer-2d read an n-texel r32f image (width a power of two >= sqrt(n), the last row
  zero-padded) through the texture unit or from a row-major buffer: each work-item walks
  `items_per_thread` texels down one column (2-D locality: a row of work-items reads rows).

Traffic (`traffic`): the n reads (4 bytes each; random adds its 4-byte index) and one 4-byte sum
per work-item, judged against the read ceiling. The on-chip variants record their working set
(the tile, the table, one work-group's private arrays), so the readout judges them against the
read roof at that size (the smallest point of the bandwidth curve, L1 on a CPU).
"""

from __future__ import annotations

import math

import numpy as np

from gpgpu.workloads.axes import Axis
from gpgpu.workloads.common import group_axis
from gpgpu.workloads.memspace import geometry
from gpgpu.workloads.spec import Cell, Check, Readout, Traffic, Variant, Workload

VALUE_LIMIT = 256  # inputs are integers 0..255: 65536 of them sum below 2^24

AXES = [
    Axis("n", "count", (2**20,), minimum=1, maximum=2**28,
         help="float32 reads per launch (global: n distinct elements; on-chip: a small table n times; "
              "2-D: an n-texel image)"),
    Axis("local_size", "int", (64,), minimum=1, maximum=1024, role="launch", help="work-group size"),
    Axis("items_per_thread", "int", (16,), minimum=1, maximum=65536, role="launch",
         help="reads per work-item (2-D: texels down one column)"),
    Axis("walk", "str", ("interleaved",), choices=("interleaved", "contiguous"), role="memory",
         help="interleaved: neighbouring work-items on neighbouring positions (grid-stride, coalesced on "
              "GPUs); contiguous: one chunk of positions per work-item (what a CPU work-item loop wants)"),
    Axis("stride", "int", (1,), minimum=1, maximum=1024, role="memory",
         help="elements between neighbouring positions of the strided walk (1: coalesced)"),
    Axis("bank_stride", "int", (1,), minimum=1, maximum=64, role="memory",
         help="local-memory words between neighbouring work-items' reads (32: one bank for a warp)"),
    Axis("table", "str", ("constant",), choices=("constant", "global"), role="memory",
         help="where the table lives: constant memory (OpenCL __constant, GLSL uniform block, Warp a "
              "by-value kernel parameter) or a global buffer"),
    Axis("array_size", "int", (16,), minimum=1, maximum=256, role="memory",
         help="floats of each work-item's private array (dynamically indexed)"),
    Axis("vector_width", "int", (1,), minimum=1, maximum=16, role="launch",
         help="global-coalesced: floats per load (1 scalar; 4, 8, 16 floatN where the API has them): a "
              "position is one vector"),
    group_axis("16x16"),
]

WALK = ("local_size", "items_per_thread", "walk")
ON_CHIP = ("local_size", "items_per_thread")

VARIANTS = [
    Variant("global-coalesced", "n elements of a global buffer, position p reads the vector_width elements "
            "from p * vector_width", WALK + ("vector_width",), traits=frozenset({"positions"})),
    Variant("global-strided", "n elements, neighbouring positions `stride` elements apart (each element "
            "still read once)", WALK + ("stride",), traits=frozenset({"positions"})),
    Variant("global-random", "n elements gathered through a seeded permutation (its index buffer read "
            "too)", WALK, traits=frozenset({"positions", "indexed"})),
    Variant("local-banks", "a 1024-float local/shared tile read at (lid * bank_stride + k) mod 1024",
            ON_CHIP + ("bank_stride",), traits=frozenset({"table"})),
    Variant("table-broadcast", "a 256-float table, every work-item reading the same element at once",
            ON_CHIP + ("table",), traits=frozenset({"table"})),
    Variant("table-divergent", "a 256-float table, each work-item reading a different element",
            ON_CHIP + ("table",), traits=frozenset({"table"})),
    Variant("private-array", "a private array of array_size floats per work-item, filled from a table, "
            "read at a dynamic index", ON_CHIP + ("array_size",), traits=frozenset({"table"})),
    Variant("image-2d", "an r32f image through the texture unit (image2d_t / sampler2D / Texture2D), "
            "column walks", ("group", "items_per_thread"), traits=frozenset({"2d", "image"})),
    Variant("buffer-2d", "the same image and walks from a row-major global buffer",
            ("group", "items_per_thread"), traits=frozenset({"2d"})),
    Variant("library", "NumPy: the per-chunk sums of x (float32 reductions over rows of a view)",
            ("items_per_thread",), baseline=True),
    Variant("library-gather", "NumPy: x[perm] (fancy indexing, a temporary), then its per-chunk sums",
            ("items_per_thread",), baseline=True, traits=frozenset({"indexed"})),
]


class Memspace(Workload):
    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self._expected: tuple[tuple, np.ndarray] | None = None  # the check runs twice per cell

    def make_inputs(self, params: dict, rng: np.random.Generator) -> dict[str, np.ndarray]:
        n = params["n"]
        return {
            "x": rng.integers(0, VALUE_LIMIT, n, dtype=np.int32).astype(np.float32),
            "perm": rng.permutation(n).astype(np.uint32),
            "table": rng.integers(0, VALUE_LIMIT, geometry.TILE, dtype=np.int32).astype(np.float32),
        }

    def reference(self, params: dict, inputs: dict) -> dict:
        # What each work-item sums depends on the variant and its launch shape, which the shared
        # inputs do not know: check() derives the sums from the cell (geometry.expected_sums).
        return {"x_total": float(inputs["x"].sum(dtype=np.float64))}

    def check(self, cell: Cell, inputs: dict, reference: dict, outputs: dict,
              context: dict | None = None) -> Check:
        got = np.asarray(outputs["sums"]).reshape(-1)
        want = self._expected_for(cell, inputs)
        if got.size != want.size:
            return Check(False, math.inf, math.inf, 0.0, f"{got.size} sums, want {want.size}")
        if not np.all(np.isfinite(got)):
            return Check(False, math.inf, math.inf, 0.0, f"{int(np.sum(~np.isfinite(got)))} sums not finite")
        err = np.abs(got.astype(np.float64) - want)
        worst = float(err.max(initial=0.0))
        rel = worst / max(float(np.abs(want).max(initial=0.0)), 1.0)
        if worst == 0:
            return Check(True, 0.0, 0.0, 0.0, f"exact: {want.size} integer sums")
        bad = np.flatnonzero(err)
        first = int(bad[0])
        return Check(False, worst, rel, 0.0, f"{bad.size} of {want.size} sums differ; sum {first}: "
                                             f"got {got[first]!r}, want {want[first]!r}")

    def _expected_for(self, cell: Cell, inputs: dict) -> np.ndarray:
        key = (cell, id(inputs["x"]))
        if self._expected is None or self._expected[0] != key:
            self._expected = None  # free the previous cell's sums first
            self._expected = (key, geometry.expected_sums(cell, inputs))
        return self._expected[1]

    def traffic(self, cell: Cell) -> Traffic:
        return geometry.traffic(cell)


WORKLOAD = Memspace(
    "memspace",
    "memory spaces compared: global walks, local banks, constant broadcast, images, private arrays",
    AXES,
    problem_axes=("n",),
    variants=VARIANTS,
    input_axes=("n",),
    readout=Readout(pivots=("stride", "bank_stride", "table", "array_size", "walk"), table_pivot="stride",
                    contrast="walk"),
    order=15,
)
