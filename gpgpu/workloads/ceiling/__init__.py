"""`ceiling`: the measured peaks every cell is judged against, taken per device in the same run.

read: a read-only vector stream with four accumulators; copy: a vector read + write stream
(bytes counted both ways); fma: independent multiply-add chains of vectors in registers, enough
of them to cover the FMA latency on every SIMD unit.

The *fixed* ceilings are the best over a small sweep of launch shapes at a working set of
max(256 MiB, 4 x last-level cache), capped by the device's largest buffer (GL: the storage-block
limit); the size used is each cell's `n`. Beside them, the *bandwidth curve*: read and copy at
working sets from 32 KiB (L1) up, each launch streaming the set `passes` times (at least
CURVE_BYTES per launch), so a small set measures its cache level, not the launch overhead. On a
GPU a small set covered once is a few work-groups (32 KiB: two of 256 work-items, 173 GB/s on an
H100, a hundredth of its L1s): there the launch holds `replicas` copies of the set's grid, each
reading the whole set, CURVE_FILL work-items in all. Every cell is judged against the roof at its
own working set (readout/ceilings.py).

Ceiling cells measure with their own stopping rule (CEILING_MEASURE: a 1% noise target, at
least 10 samples), whatever the preset's, since every fraction of a run depends on them.
"""

from __future__ import annotations

import math

import numpy as np

from gpgpu.backends.base import DeviceInfo
from gpgpu.workloads.axes import Axis
from gpgpu.workloads.common import aligned_empty
from gpgpu.workloads.spec import Cell, Check, Traffic, Variant, Workload

MIB = 2**20
FMA_ITERATIONS = 1024
FMA_M, FMA_C = 0.999, 0.001  # a <- a * m + c converges to 1: stable in float32
# Launch shapes swept per device: (local_size, items_per_thread as vectors, access, vector width)
SHAPES = {
    "gpu": [(256, 4, "strided", 4), (512, 8, "strided", 4), (1024, 16, "strided", 4),
            (256, 32, "strided", 4)],
    # one chunk per work-item suits PoCL and llvmpipe; Warp's single CPU thread prefers strided;
    # float16 loads fill AVX-512 registers (APIs without them skip that shape with the reason)
    "cpu": [(16, 1024, "contiguous", 4), (256, 16, "strided", 4), (16, 64, "contiguous", 16)],
}
# The bandwidth curve: one shape per device kind (that of the fixed sweep that suits small sets)
CURVE_SHAPES = {"gpu": [(256, 4, "strided", 4)], "cpu": [(16, 16, "contiguous", 16)]}
CURVE_WIDTHS = {"opencl": 16}  # the curve's vector width where an API has float16; 4 elsewhere
CURVE_SIZES = tuple(2**k for k in (15, 18, 21, 24, 27))  # bytes: L1, L2, L2/L3, L3, DRAM
CURVE_BYTES = 64 * MIB  # streamed per launch at least, so one launch outlasts its overhead
CURVE_FILL = {"gpu": 2**18}  # work-items a GPU curve launch holds at least (replicas of a small set)
# The fixed working set's floor: on a GPU one launch over 256 MiB read 3.95 TB/s on the H200,
# where the vec4 reduce read 4.33 over 1 GiB (a 256 MiB launch is short enough for its ramp and
# tail to show). Four passes over the 256 MiB set instead read 12 TB/s, far past HBM: most likely
# each work-item's re-reads of its own items hit the caches.
FIXED_FLOOR = {"gpu": 1024 * MIB, "cpu": 256 * MIB}
# FMA: (local_size, chains, vector width); the widths an API lacks skip with the reason
FMA_SHAPES = {"gpu": [(256, 8, 1), (256, 16, 1), (128, 8, 4)], "cpu": [(64, 16, 16), (256, 8, 16), (64, 16, 4)]}
FMA_THREADS = {"gpu": 2**18, "cpu": 2**14}  # a few ms a launch: long enough to outlast scheduling noise
CEILING_MEASURE = {"warmup": 2, "min_samples": 10, "noise_target": 0.01, "budget_s": 0.5}
PATTERN = 2**16  # the stream's values repeat with this period (drawn once, seeded)

AXES = [
    Axis("n", "pow2", (2**26,), minimum=2**10, maximum=2**30, help="float32 elements (read, copy) or threads (fma)"),
    Axis("passes", "int", (1,), minimum=1, maximum=2**20, help="times one launch streams the working set"),
    Axis("replicas", "int", (1,), minimum=1, maximum=2**16,
         help="copies of the working set's grid in one launch, each reading the whole set (a GPU's small sets)"),
    Axis("local_size", "int", (256,), minimum=1, maximum=1024, role="launch"),
    Axis("items_per_thread", "int", (4,), minimum=1, maximum=65536, role="launch"),
    Axis("access", "str", ("strided",), choices=("strided", "contiguous"), role="memory"),
    Axis("vector_width", "int", (4,), minimum=1, maximum=16, role="launch", help="floats per load or per chain"),
    Axis("chains", "int", (8,), minimum=1, maximum=32, role="launch", help="independent FMA chains per work-item"),
]

STREAM_AXES = ("passes", "replicas", "local_size", "items_per_thread", "access", "vector_width")
VARIANTS = [
    Variant("read", "read-only vector stream, four accumulators", STREAM_AXES),
    Variant("copy", "vector read + write stream", STREAM_AXES),
    Variant("fma", "independent vector FMA chains in registers (n = threads)", ("local_size", "chains", "vector_width")),
]


class Ceiling(Workload):
    def make_inputs(self, params: dict, rng: np.random.Generator) -> dict[str, np.ndarray]:
        # Small positive integers: every partial sum is exact, so a skipped element shows. A
        # seeded block repeated: gigabytes of input in the time of a copy, not of a draw.
        n = params["n"]
        block = rng.integers(1, 5, min(n, PATTERN), dtype=np.uint8).astype(np.float32)
        x = aligned_empty(n, np.float32)  # a zero-copy device may load it with 64-byte vectors
        x[: block.size] = block
        filled = block.size
        while filled < n:  # doubling copies: log2(n / PATTERN) memcpys
            step = min(filled, n - filled)
            x[filled: filled + step] = x[:step]
            filled += step
        return {"x": x, "block": block}

    def reference(self, params: dict, inputs: dict) -> dict:
        n, block = params["n"], inputs["block"]
        whole, rest = divmod(n, block.size)
        total = whole * float(block.sum(dtype=np.float64)) + float(block[:rest].sum(dtype=np.float64))
        return {"total": total * params.get("passes", 1) * params.get("replicas", 1)}

    def check(self, cell: Cell, inputs: dict, reference: dict, outputs: dict,
              context: dict | None = None) -> Check:
        out = np.asarray(outputs["result"])
        if cell.variant == "read":
            if not np.all(np.isfinite(out)):
                return Check(False, math.inf, math.inf, 0.0, "non-finite output")
            total = math.fsum(out.astype(np.float64))
            err = abs(total - reference["total"])
            return Check(err == 0, err, err / reference["total"], 0.0, "exact integer sum")
        if cell.variant == "copy":
            if np.array_equal(out, inputs["x"]):  # no temporaries the size of the working set
                return Check(True, 0.0, 0.0, 0.0, "bit-exact copy")
            bad = int(np.count_nonzero(out != inputs["x"]))
            return Check(False, math.inf, math.inf, 0.0, f"{bad} elements differ")
        p = cell.p
        want = fma_reference(inputs["x"][: out.size], p["chains"], p["vector_width"])
        err = float(np.max(np.abs(out - want)))
        tol = 1e-6 * p["chains"] * p["vector_width"] * FMA_ITERATIONS  # float32 steps that converge
        return Check(err <= tol, err, err, tol, f"{FMA_ITERATIONS} iterations x {p['chains']} chains x "
                                               f"{p['vector_width']} lanes")

    def traffic(self, cell: Cell) -> Traffic:
        """Bytes streamed per launch (the working set times its passes and replicas); the working
        set itself (what decides the cache level) is `n` elements."""
        p = cell.p
        n, passes = p["n"], p.get("passes", 1) * p.get("replicas", 1)
        if cell.variant == "read":
            return Traffic(4 * n * passes, 0, n * passes, kind="read")
        if cell.variant == "copy":
            return Traffic(4 * n * passes, 4 * n * passes, 0, kind="copy")
        return Traffic(4 * n, 4 * n, 2 * FMA_ITERATIONS * p["chains"] * p["vector_width"] * n, kind="fma")



def fma_reference(x: np.ndarray, chains: int, width: int) -> np.ndarray:
    """What each thread's chains sum to after FMA_ITERATIONS steps (float64): chain c, lane l
    starts at x + 0.125 c + 0.0625 l, and the affine step has a closed form."""
    total = np.zeros(x.size, np.float64)
    mk = FMA_M**FMA_ITERATIONS
    for chain in range(chains):
        for lane in range(width):
            a0 = x.astype(np.float64) + 0.125 * chain + 0.0625 * lane
            total += mk * a0 + FMA_C * (1 - mk) / (1 - FMA_M)
    return total


def working_set_bytes(info: DeviceInfo) -> tuple[int, str]:
    """max(floor, 4 x LLC), rounded to a power of two, capped by what one buffer may hold; the
    floor is 256 MiB on a CPU, 1 GiB on a GPU (FIXED_FLOOR)."""
    floor = FIXED_FLOOR.get(info.kind, 256 * MIB)
    want = max(floor, 4 * (info.llc_bytes or 0))
    want = 1 << (want - 1).bit_length()
    caps = {"max allocation": info.max_alloc_bytes,
            "a quarter of device memory": (info.global_mem_bytes or 0) // 4 or None}
    cap_name, cap = min(((k, v) for k, v in caps.items() if v), key=lambda kv: kv[1],
                        default=(None, None))
    if cap is not None and cap < want:
        return 1 << (cap.bit_length() - 1), f"capped by {cap_name} ({cap // MIB} MiB)"
    return want, "4x last-level cache" if want > floor else f"{floor // MIB} MiB floor"


def cells_for(info: DeviceInfo, largest_working_set: int | None = None) -> list[Cell]:
    """The ceiling sweep of one device: the fixed working set over launch shapes, the bandwidth
    curve below it, and the FMA shapes. A cell is judged against the curve's point at the largest
    working set not above its own (readout.ceilings.roof_at), so where every cell of the run keeps
    less than the fixed set live (`largest_working_set`, the quick run's case) the fixed set's
    gigabytes, most of a cold quick run's ceiling time, would judge nothing and are left out."""
    nbytes, _ = working_set_bytes(info)
    cells = []
    fixed_shapes = SHAPES[info.kind] if largest_working_set is None or largest_working_set >= nbytes else []
    for ls, ipt, access, width in fixed_shapes:
        for variant in ("read", "copy"):  # copy's working set is its two buffers
            n = nbytes // 4 // (2 if variant == "copy" else 1)
            cells.append(_stream_cell(info, variant, n, 1, ls, ipt, access, width))
    for size in (s for s in CURVE_SIZES if s < nbytes):
        for ls, ipt, access, width in CURVE_SHAPES[info.kind]:
            width = min(width, CURVE_WIDTHS.get(info.backend, 4))
            for variant in ("read", "copy"):
                n = size // 4 // (2 if variant == "copy" else 1)  # copy's working set is both buffers
                ipt_here = max(1, min(ipt, n // (width * ls)))  # a few work-groups at least
                once = _stream_cell(info, variant, n, 1, ls, ipt_here, access, width)  # the set covered once
                replicas = max(1, CURVE_FILL.get(info.kind, 0) // set_items(once))
                passes = min(max(1, CURVE_BYTES // (size * replicas)), exact_passes(ipt_here, width))
                limit = info.features.get("loop_limit")
                if limit:  # Mesa's software rasterizers end a shader's loops after this many steps
                    passes = max(1, min(passes, limit // (2 * (ipt_here + 1))))
                cells.append(_stream_cell(info, variant, n, passes, ls, ipt_here, access, width, replicas))
    for ls, chains, width in FMA_SHAPES[info.kind]:
        cells.append(Cell("ceiling", "fma", info.slug, (("n", FMA_THREADS[info.kind]), ("local_size", ls),
                                                         ("chains", chains), ("vector_width", width))))
    return cells


def _stream_cell(info: DeviceInfo, variant: str, n: int, passes: int, ls: int, ipt: int, access: str,
                 width: int, replicas: int = 1) -> Cell:
    return Cell("ceiling", variant, info.slug, (("n", n), ("passes", passes), ("replicas", replicas),
                                                ("local_size", ls), ("items_per_thread", ipt), ("access", access),
                                                ("vector_width", width)))


def exact_passes(items: int, width: int) -> int:
    """Most passes for which a read's per-work-item float32 partial stays an exact integer:
    items x width x passes values of at most 4 under 2^24."""
    return max(1, 2**22 // (items * width))


WORKLOAD = Ceiling("ceiling", "device ceilings: read, copy, fma, and the bandwidth curve", AXES,
                   problem_axes=("n", "passes"), variants=VARIANTS, input_axes=("n",),
                   # a read's total counts its passes and replicas: a copy of the same n with more
                   # passes (the GPU's fixed copy beside the curve's read) must not lend it its own
                   reference_axes=("passes", "replicas"))
WORKLOAD.measure = CEILING_MEASURE


def input_strategy(info: DeviceInfo) -> str:
    """Where a ceiling's input lives: on a CPU device that can read host memory in place, the
    host array itself (an upload of gigabytes would cost more than the measurement); else a copy."""
    return "zero-copy" if info.kind == "cpu" and info.host_memory.get("zero-copy") is None else "copy"


def working_set_of(cell: Cell) -> int:
    """Bytes a ceiling cell keeps live, whatever its passes: the stream's buffers (read: the
    input; copy: input and output), or the fma's input and output."""
    n = cell.p["n"]
    return 4 * n * (1 if cell.variant == "read" else 2)


def set_groups(cell: Cell) -> int:
    """Work-groups covering the working set once: each work-item takes items_per_thread vectors."""
    p = cell.p
    vectors = p["n"] // p.get("vector_width", 4)
    return math.ceil(math.ceil(vectors / p["items_per_thread"]) / p["local_size"])


def set_items(cell: Cell) -> int:
    """Work-items covering the working set once (the kernels' grid stride)."""
    return set_groups(cell) * cell.p["local_size"]


def stream_groups(cell: Cell) -> int:
    """Work-groups of a read/copy launch: the set's, once per replica."""
    return set_groups(cell) * cell.p.get("replicas", 1)


def fma_groups(cell: Cell) -> int:
    return math.ceil(cell.p["n"] / cell.p["local_size"])


def defines(cell: Cell) -> dict[str, object]:
    p = cell.p
    return {
        "LOCAL_SIZE": p["local_size"],
        "ITEMS_PER_THREAD": p.get("items_per_thread", 1),
        "ACCESS_CONTIGUOUS": int(p.get("access") == "contiguous"),
        "VECTOR_WIDTH": p.get("vector_width", 4),
        "FMA_ITERATIONS": FMA_ITERATIONS,
        "FMA_CHAINS": p.get("chains", 1),
        "FMA_M": f"{FMA_M}f",
        "FMA_C": f"{FMA_C}f",
    }


def require_vector_width(cell: Cell, supported: tuple[int, ...], reason: str) -> None:
    """The wide CPU shapes exist where the API has such vectors; elsewhere a skip."""
    from gpgpu.errors import Skip

    width = cell.p.get("vector_width", 4)
    if width not in supported:
        raise Skip(f"vector_width={width}: {reason}")
