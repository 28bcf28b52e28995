"""`ceiling`: the measured peaks every cell is judged against, taken per device in the same run.

read: a read-only float4 stream with several accumulators; copy: a float4 read + write stream
(bytes counted both ways); fma: independent fused multiply-add chains in registers. Each is the
best over a small sweep of its own launch shapes, at a fixed working set of max(256 MiB,
4 x last-level cache), capped by the device's largest buffer (GL: the storage-block limit); the
size used is each ceiling cell's `n`.
"""

from __future__ import annotations

import math

import numpy as np

from gpgpu.backends.base import DeviceInfo
from gpgpu.workloads.axes import Axis
from gpgpu.workloads.spec import Cell, Check, Traffic, Variant, Workload

MIB = 2**20
FMA_ITERATIONS = 1024
FMA_CHAINS = 8
FMA_M, FMA_C = 0.999, 0.001  # a <- a * m + c converges to 1: stable in float32
# Launch shapes swept per device: (local_size, items_per_thread as vectors, access, vector width)
SHAPES = {
    "gpu": [(256, 4, "strided", 4), (512, 8, "strided", 4), (1024, 16, "strided", 4),
            (256, 32, "strided", 4)],
    # one chunk per work-item suits PoCL and llvmpipe; Warp's single CPU thread prefers strided;
    # float16 loads fill AVX-512 registers (APIs without them skip that shape with the reason)
    "cpu": [(16, 1024, "contiguous", 4), (256, 16, "strided", 4), (16, 64, "contiguous", 16)],
}
FMA_THREADS = {"gpu": 2**18, "cpu": 2**10}

AXES = [
    Axis("n", "pow2", (2**26,), minimum=2**10, maximum=2**30, help="float32 elements streamed"),
    Axis("local_size", "int", (256,), minimum=1, maximum=1024, role="launch"),
    Axis("items_per_thread", "int", (4,), minimum=1, maximum=65536, role="launch"),
    Axis("access", "str", ("strided",), choices=("strided", "contiguous"), role="memory"),
    Axis("vector_width", "int", (4,), minimum=4, maximum=16, role="launch", help="floats per load"),
]

VARIANTS = [
    Variant("read", "read-only vector stream, four accumulators",
            ("local_size", "items_per_thread", "access", "vector_width")),
    Variant("copy", "vector read + write stream",
            ("local_size", "items_per_thread", "access", "vector_width")),
    Variant("fma", "independent FMA chains in registers (n = threads)", ("local_size",)),
]


class Ceiling(Workload):
    def make_inputs(self, params: dict, rng: np.random.Generator) -> dict[str, np.ndarray]:
        # Small positive integers: every partial sum is exact, so a skipped element shows.
        return {"x": rng.integers(1, 5, params["n"], dtype=np.uint8).astype(np.float32)}

    def reference(self, params: dict, inputs: dict) -> dict:
        return {"total": float(inputs["x"].sum(dtype=np.float64))}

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
        want = fma_reference(inputs["x"][: out.size])
        err = float(np.max(np.abs(out - want)))
        return Check(err <= 1e-3, err, err, 1e-3, f"{FMA_ITERATIONS} iterations x {FMA_CHAINS} chains")

    def traffic(self, cell: Cell) -> Traffic:
        n = cell.p["n"]
        if cell.variant == "read":
            return Traffic(4 * n, 0, n, kind="read")
        if cell.variant == "copy":
            return Traffic(4 * n, 4 * n, 0, kind="copy")
        return Traffic(4 * n, 4 * n, 2 * FMA_ITERATIONS * FMA_CHAINS * n, kind="fma")


def fma_reference(x: np.ndarray) -> np.ndarray:
    """What each thread's FMA_CHAINS chains sum to after FMA_ITERATIONS steps (float64)."""
    total = np.zeros(x.size, np.float64)
    mk = FMA_M**FMA_ITERATIONS
    for chain in range(FMA_CHAINS):
        a0 = x.astype(np.float64) + 0.125 * chain
        total += mk * a0 + FMA_C * (1 - mk) / (1 - FMA_M)
    return total


def working_set_bytes(info: DeviceInfo) -> tuple[int, str]:
    """max(256 MiB, 4 x LLC), rounded to a power of two, capped by what one buffer may hold."""
    want = max(256 * MIB, 4 * (info.llc_bytes or 0))
    want = 1 << (want - 1).bit_length()
    caps = {"max allocation": info.max_alloc_bytes,
            "a quarter of device memory": (info.global_mem_bytes or 0) // 4 or None}
    cap_name, cap = min(((k, v) for k, v in caps.items() if v), key=lambda kv: kv[1],
                        default=(None, None))
    if cap is not None and cap < want:
        return 1 << (cap.bit_length() - 1), f"capped by {cap_name} ({cap // MIB} MiB)"
    return want, "4x last-level cache" if want > 256 * MIB else "256 MiB floor"


def cells_for(info: DeviceInfo) -> list[Cell]:
    """The ceiling sweep of one device."""
    nbytes, _ = working_set_bytes(info)
    n = nbytes // 4
    cells = []
    for ls, ipt, access, width in SHAPES[info.kind]:
        for variant in ("read", "copy"):
            params = (("n", n), ("local_size", ls), ("items_per_thread", ipt), ("access", access),
                      ("vector_width", width))
            cells.append(Cell("ceiling", variant, info.slug, params))
    for ls in (256,) if info.kind == "cpu" else (128, 256):
        cells.append(Cell("ceiling", "fma", info.slug, (("n", FMA_THREADS[info.kind]), ("local_size", ls))))
    return cells


WORKLOAD = Ceiling("ceiling", "device ceilings: read, copy, fma", AXES, problem_axes=("n",),
                   variants=VARIANTS, input_axes=("n",))


def stream_groups(cell: Cell) -> int:
    """Work-groups of a read/copy launch: each work-item takes items_per_thread vectors."""
    p = cell.p
    vectors = p["n"] // p.get("vector_width", 4)
    return math.ceil(math.ceil(vectors / p["items_per_thread"]) / p["local_size"])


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
        "FMA_CHAINS": FMA_CHAINS,
        "FMA_M": f"{FMA_M}f",
        "FMA_C": f"{FMA_C}f",
    }


def require_vector_width(cell: Cell, supported: tuple[int, ...], reason: str) -> None:
    """The 16-wide CPU shape exists where the API has such vectors; elsewhere a skip."""
    from gpgpu.errors import Skip

    width = cell.p.get("vector_width", 4)
    if cell.variant != "fma" and width not in supported:
        raise Skip(f"vector_width={width}: {reason}")
