"""`sort`: bin N particles into a uniform grid of G^3 cells, sorted by cell, as a particle or SPH
step needs it before every neighbour search (the CUDA `particles` sample's calcHash + sort_by_key
+ reorderDataAndFindCellStart; Hoetzlein's counting-sort grid of Fluids v3).

Inputs. `positions`: n x float4 (x, y, z, w = 1), seeded NumPy. data=uniform: uniform in the box
[-1, 1)^3. data=clustered: half the particles uniform, half in 8 Gaussian clusters (centres uniform
in [-0.8, 0.8)^3, sigma half a cell width along each axis), so a few cells hold thousands of particles
and many hold none: the atomics of a counting sort contend, and particles beyond the box are
clamped into its border cells.

The grid. Origin (-1, -1, -1), cell size 2 / G, G cells per side. A particle's integer coordinate
along each axis is clamp(floor((p - origin) * inv_cell), 0, G - 1) with inv_cell = float32(G / 2),
computed in float32: one subtraction and one multiplication, each correctly rounded in every API
(no division: OpenCL's and GLSL's single-precision divisions may be 2.5 ulp off; no expression a
compiler may contract into an FMA), so every backend agrees with NumPy bit for bit. The cell id
is (gz * G + gy) * G + gx (x fastest).

Outputs, checked EXACTLY:
  order       uint32 x n: particle indices sorted by cell, ascending index within a cell (the
              stable sort, so the result is unique): np.argsort(cell, kind="stable")
  cell_start  uint32 x (G^3 + 1): cell c's particles are order[cell_start[c]:cell_start[c + 1]];
              concatenate([0], cumsum(bincount(cell, minlength=G^3)))

Variants (kernels/sort/; the launch geometry every language shares is geometry.py):
  counting  counting sort by cell. (1) one work-item per particle: its cell id, and
            rank = atomic_inc(&count[cell]) (the atomic histogram; the returned old value is the
            particle's slot within its cell, in whatever order the atomics landed); (2) exclusive
            scan of the G^3 + 1 counts (the multi-level three-phase Blelloch scan of the `scan`
            workload, ported) = cell_start; (3) scatter order[cell_start[c] + rank] = i, which
            groups every cell but in a nondeterministic order within it; (4) the deterministic
            fix-up: each cell's segment sorted by particle index (one work-item per cell, an
            insertion sort, for segments of up to SMALL_CELL particles; longer segments are listed
            and sorted cooperatively by a work-group each, a bitonic network in global memory;
            Warp, which has no work-group barrier in SIMT code, heap-sorts them on one thread).
            Stable by the fix-up, not by the scatter: so the atomics may land in any order.
            Its cost follows the crowding: a cell of k particles is one work-group's
            k log^2 k / 2 bitonic network (Warp: one thread's k log k heap sort), so clustered
            data leaves the fix-up to a few groups; where a device limits shader loops (llvmpipe,
            65535 iterations) a fix-up too long for it is a skip with the reason.
  radix     LSD radix sort of (cell, index) pairs, radix_bits per pass over the
            bit_length(G^3 - 1) key bits: per pass a per-block digit histogram (each work-item
            counts into its own column of a digits x local_size matrix in local memory, no atomics;
            Warp's tiles: tile_atomic_add_indexed; a block is local_size x items_per_thread keys),
            an exclusive scan of the histogram in (digit, block) order, and a stable scatter:
            each block sorts itself by digit in local memory (one counting sort: each work-item
            counts the digits of its consecutive keys into its column of the matrix, whose
            digit-major exclusive scan is where each of its keys goes; Warp: tile_sort of the key
            digit * block + position; Warp's CPU device, one thread a block: plain loops), then
            writes each key to its digit's offset for the block plus its rank among the block's
            keys of that digit. Stable by construction (the count matrix bounds radix_bits x
            local_size by the local memory: skipped beyond).
            cell_start then comes from the sorted keys in O(n + G^3): each boundary of the
            sorted keys marks its cells' first and one-past-last positions, their differences
            are the counts, whose exclusive scan is cell_start (no search, no long loop; the
            CUDA sample's reorderDataAndFindCellStart writes cellStart / cellEnd the same way,
            with 0xFFFFFFFF for empty cells where these offsets need the next cell's start).
  library   numpy (argsort kind="stable" + bincount / cumsum), jax (jnp.argsort stable,
            bincount, cumsum, jitted), cupy (argsort, always stable; bincount, cumsum), warp
            (warp.utils.radix_sort_pairs, then cell_start from the sorted keys as radix).

The figure: GB/s of compulsory traffic (positions read, order and cell_start written); keys/s is
n over the time (launch_shape states n and the passes). Each variant's own traffic model (radix:
passes x (keys + values read and written), histograms and scans) is stored beside it.

Host-side reuse: each kernel backend module has a `GridBuilder` (sort.opencl.GridBuilder,
sort.glsl.GridBuilder, sort.warp.GridBuilder) that, given a device and the grid, enqueues the
build on a positions buffer and returns (order, cell_start) device buffers: what the particles and
SPH workloads consume.
"""

from __future__ import annotations

import math

import numpy as np

from gpgpu.workloads.axes import Axis
from gpgpu.workloads.common import host_memory_axis
from gpgpu.workloads.spec import Cell, Check, Readout, Traffic, Variant, Work, Workload

ORIGIN = -1.0  # every axis: the box is [ORIGIN, ORIGIN + BOX)^3
BOX = 2.0
CLUSTERS = 8
CLUSTER_SIGMA_CELLS = 0.5  # cluster spread, in cell widths
CLUSTER_FRACTION = 0.5  # of the particles, the rest uniform

AXES = [
    Axis("n", "count", (2**20,), minimum=1, maximum=2**26, help="particles (any n >= 1)"),
    Axis("grid", "int", (64,), minimum=1, maximum=256, help="cells per side: G^3 cells over the box [-1, 1)^3"),
    Axis("data", "str", ("uniform",), choices=("uniform", "clustered"), role="data",
         help="uniform in the box; clustered: half in 8 tight Gaussian clusters (crowded cells)"),
    host_memory_axis(),
    Axis("local_size", "int", (64,), minimum=1, maximum=1024, role="launch",
         help="work-group size (a power of two: the block scans are trees)"),
    Axis("items_per_thread", "int", (16,), minimum=1, maximum=64, role="launch",
         help="keys per work-item of a block (block = local_size x items), for the radix passes and scans"),
    Axis("radix_bits", "int", (6,), minimum=1, maximum=8, role="launch",
         help="key bits sorted per radix pass (2^bits digits)"),
]

VARIANTS = [
    Variant("counting", "counting sort: atomic histogram whose returned slots scatter each particle into its "
            "cell, multi-level scan of the counts, then a deterministic per-cell sort by index (the fix-up "
            "that makes the atomic order stable)", ("local_size", "items_per_thread"),
            traits=frozenset({"atomics"})),
    Variant("radix", "LSD radix sort of (cell, index) pairs: per pass block digit histograms, a scan over "
            "(digit, block), a stable scatter through a block-local counting sort; cell_start from the "
            "sorted keys' cell bounds", ("local_size", "items_per_thread", "radix_bits"),
            traits=frozenset({"local"})),
    Variant("library", "the library sort: numpy.argsort(kind='stable'), jax.numpy.argsort(stable=True), "
            "cupy.argsort (CUB), warp.utils.radix_sort_pairs; cell_start from a histogram or search",
            baseline=True),
]


def inv_cell(grid: int) -> np.float32:
    """Cells per unit length along an axis, as every kernel takes it (float32)."""
    return np.float32(grid / BOX)


def cell_ids(positions: np.ndarray, grid: int) -> np.ndarray:
    """Each particle's linear cell id (uint32), in float32 exactly as the kernels compute it."""
    p = np.asarray(positions, np.float32)
    scaled = (p[:, :3] - np.float32(ORIGIN)) * inv_cell(grid)  # float32 subtract, float32 multiply
    coords = np.clip(np.floor(scaled), 0, grid - 1).astype(np.int64)
    return ((coords[:, 2] * grid + coords[:, 1]) * grid + coords[:, 0]).astype(np.uint32)


def cell_start_of(cells: np.ndarray, grid: int) -> np.ndarray:
    """concatenate([0], cumsum(bincount(cells, minlength=G^3))) as uint32."""
    counts = np.bincount(cells, minlength=grid**3)
    out = np.zeros(grid**3 + 1, np.uint32)
    np.cumsum(counts, out=out[1:])
    return out


def neighbour_counts(positions: np.ndarray, grid: int, order: np.ndarray, cell_start: np.ndarray,
                     queries: np.ndarray, radius: float) -> np.ndarray:
    """For each query particle, how many particles (itself included) lie within `radius`
    (squared distances in float64, <= radius^2), found through the 27 cells around its cell of
    the sorted grid (order, cell_start): what a particles or SPH gather does. Exact against brute
    force for radius <= one cell width (clamped coordinates only bring cells closer)."""
    p = np.asarray(positions, np.float64)[:, :3]
    cells = cell_ids(positions, grid).astype(np.int64)
    out = np.zeros(len(queries), np.int64)
    for qi, q in enumerate(queries):
        c = int(cells[q])
        cx, cy, cz = c % grid, (c // grid) % grid, c // (grid * grid)
        found = 0
        for dz in (-1, 0, 1):
            for dy in (-1, 0, 1):
                for dx in (-1, 0, 1):
                    x, y, z = cx + dx, cy + dy, cz + dz
                    if not (0 <= x < grid and 0 <= y < grid and 0 <= z < grid):
                        continue
                    nc = (z * grid + y) * grid + x
                    members = order[cell_start[nc]:cell_start[nc + 1]].astype(np.int64)
                    d2 = ((p[members] - p[q]) ** 2).sum(axis=1)
                    found += int(np.count_nonzero(d2 <= radius * radius))
        out[qi] = found
    return out


class Sort(Workload):
    def make_inputs(self, params: dict, rng: np.random.Generator) -> dict[str, np.ndarray]:
        n, grid = params["n"], params["grid"]
        pos = np.ones((n, 4), np.float32)  # w = 1: a mass, unused by the sort
        pos[:, :3] = rng.uniform(ORIGIN, ORIGIN + BOX, (n, 3)).astype(np.float32)
        if params["data"] == "clustered":
            clustered = rng.random(n) < CLUSTER_FRACTION
            centres = rng.uniform(-0.8, 0.8, (CLUSTERS, 3))
            which = rng.integers(0, CLUSTERS, int(clustered.sum()))
            sigma = CLUSTER_SIGMA_CELLS * BOX / grid
            pos[clustered, :3] = (centres[which] + rng.normal(0.0, sigma, (which.size, 3))).astype(np.float32)
        return {"positions": pos}

    def reference(self, params: dict, inputs: dict) -> dict:
        cells = cell_ids(inputs["positions"], params["grid"])
        return {"order": np.argsort(cells, kind="stable").astype(np.uint32),
                "cell_start": cell_start_of(cells, params["grid"])}

    def check(self, cell: Cell, inputs: dict, reference: dict, outputs: dict,
              context: dict | None = None) -> Check:
        """Exact: every entry of order and cell_start equals the stable NumPy sort's."""
        details, wrong_total, worst = [], 0, 0.0
        for name in ("order", "cell_start"):
            if name not in outputs:
                return Check(False, math.inf, math.inf, 0.0, f"no {name} output")
            got, want = np.asarray(outputs[name]).reshape(-1), reference[name]
            if got.size != want.size:
                return Check(False, math.inf, math.inf, 0.0, f"{name}: {got.size} values, want {want.size}")
            if got.dtype != np.uint32:
                return Check(False, math.inf, math.inf, 0.0, f"{name} stored as {got.dtype}, want uint32")
            wrong = np.flatnonzero(got != want)
            if wrong.size:
                i = int(wrong[0])
                wrong_total += wrong.size
                worst = max(worst, float(np.abs(got[wrong].astype(np.int64) - want[wrong].astype(np.int64)).max()))
                details.append(f"{name}: {wrong.size} entries differ, first at {i}: got {got[i]}, want {want[i]}")
        if wrong_total:
            return Check(False, worst, wrong_total / (reference["order"].size + reference["cell_start"].size), 0.0,
                         "; ".join(details))
        return Check(True, 0.0, 0.0, 0.0, "exact (order and cell_start)")

    def traffic(self, cell: Cell) -> Traffic:
        """Compulsory: the float4 positions read once, order and cell_start written once."""
        n, cells = cell.p["n"], cell.p["grid"] ** 3
        return Traffic(bytes_read=16 * n, bytes_written=4 * n + 4 * (cells + 1), flops=0, kind="copy")

    def work(self, cell: Cell) -> Work:
        """Particles binned per call (keys sorted, as sort benchmarks count)."""
        return Work(cell.p["n"], "keys")


WORKLOAD = Sort(
    "sort",
    "bin particles into a uniform grid: order (stable by cell) and cell_start",
    AXES,
    problem_axes=("n", "grid", "data", "host_memory"),
    variants=VARIANTS,
    input_axes=("n", "grid", "data"),
    readout=Readout(pivots=("grid", "data"), table_pivot="grid"),
    order=25,
)
