"""`reduce`: sum, min, max and dot of float32 vectors.

Tolerance (DESIGN.md, portability traps): min/max are bit-exact; the integer-valued case is exact
for every order; sum/dot of normal inputs are bounded by the longest serial chain of additions the
variant performs: (ceil(log2 n) + chain + 2) * 2^-24 * sum|x_i| against float64.
"""

from __future__ import annotations

import math

import numpy as np

from gpgpu.errors import Skip
from gpgpu.workloads.axes import Axis
from gpgpu.workloads.common import host_memory_axis
from gpgpu.workloads.spec import Cell, Check, Readout, Traffic, Variant, Workload

OPS = ("sum", "min", "max", "dot")
IDENTITY = {"sum": 0.0, "dot": 0.0, "min": math.inf, "max": -math.inf}

AXES = [
    Axis("n", "count", (2**20,), minimum=1, maximum=2**28, help="vector length (any n >= 1)"),
    Axis("op", "str", ("sum",), choices=OPS),
    Axis("data", "str", ("normal",), choices=("normal", "integer", "cancelling"), role="data",
         help="normal: mean-zero float32; integer: integer-valued, exact in any order; cancelling: "
              "pairs +b, -b of b ~ 1e8 among values in [0, 1), which a plain float32 sum loses"),
    host_memory_axis(),
    Axis("local_size", "int", (256,), minimum=1, maximum=1024, role="launch", help="work-group size"),
    Axis("items_per_thread", "int", (16,), minimum=1, maximum=65536, role="launch"),
    Axis("access", "str", ("strided",), choices=("strided", "contiguous"), role="memory",
         help="strided: grid-stride (coalesced on GPUs); contiguous: one chunk per work-item"),
    Axis("vector_width", "int", (4,), minimum=4, maximum=16, role="launch",
         help="floats per load in `private` (4, 8 or 16: float4/8/16 where the API has them)"),
    Axis("finish", "str", ("two-pass",), choices=("two-pass", "atomic"), role="memory",
         help="combine work-group results by a second pass or one atomic per work-group"),
    Axis("local_extra", "int", (0,), minimum=0, maximum=2**20, role="launch",
         help="bytes of local/shared memory each work-group of tree-local reserves beyond its scratch, "
              "unused by the reduction (a multiple of 4): fewer groups fit a compute unit as it grows"),
]

VARIANTS = [
    Variant("atomic", "every element combined into one global value by an atomic (scatter)",
            ("local_size",)),
    Variant("tree-local", "work-group tree in local/shared memory, first add during load; two passes",
            ("local_size", "local_extra")),
    Variant("coarsened", "each work-item folds items_per_thread elements, then a work-group tree",
            ("local_size", "items_per_thread", "access", "finish")),
    Variant("subgroup", "coarsened loop, then subgroup / warp-shuffle reductions; two passes",
            ("local_size", "items_per_thread")),
    Variant("vec4", "coarsened loop over float4 loads, then a work-group tree; two passes",
            ("local_size", "items_per_thread", "access")),
    Variant("private", "vector loads into private accumulators only (no local memory, no "
            "barriers), one partial per work-item; two passes",
            ("local_size", "items_per_thread", "access", "vector_width")),
    Variant("compensated", "every addition an error-free TwoSum, the rounding errors summed apart and "
            "added at the end (Ogita, Rump & Oishi's Sum2), per work-item then across them; sums only",
            ("local_size", "items_per_thread", "access"), traits=frozenset({"compensated"})),
    Variant("library", "the library call: numpy, jnp, cupy (CUB), Warp's array_sum (CUB)",
            baseline=True),
]


class Reduce(Workload):
    def make_inputs(self, params: dict, rng: np.random.Generator) -> dict[str, np.ndarray]:
        n, op = params["n"], params["op"]
        if params["data"] in ("normal", "cancelling"):
            draw = lambda: rng.standard_normal(n, dtype=np.float32)  # noqa: E731
        else:
            bound = integer_bound(n, op)
            if bound < 1:
                raise Skip(f"integer-exact {op} needs n * max|x| < 2^24; n={n} is too long")
            draw = lambda: rng.integers(-bound, bound + 1, n).astype(np.float32)  # noqa: E731
        if params["data"] == "cancelling":
            draw = lambda: cancelling(n, rng)  # noqa: E731
        inputs = {"x": draw()}
        if op == "dot":
            inputs["y"] = draw()
        return inputs

    def reference(self, params: dict, inputs: dict) -> dict:
        x = inputs["x"]
        op = params["op"]
        # float64 pairwise sums: error ~1e-16 relative, far below any float32 tolerance, and
        # exact for the integer-valued case (every partial sum < 2^53).
        if op == "sum":
            value = float(np.sum(x, dtype=np.float64))
            magnitude = float(np.abs(x).sum(dtype=np.float64))
        elif op == "dot":
            prod = x.astype(np.float64) * inputs["y"]
            value, magnitude = float(prod.sum()), float(np.abs(prod).sum())
        else:
            value = float(x.min() if op == "min" else x.max())
            magnitude = abs(value)
        return {"result": value, "magnitude": magnitude}

    def check(self, cell: Cell, inputs: dict, reference: dict, outputs: dict,
              context: dict | None = None) -> Check:
        p = cell.p
        got = np.asarray(outputs["result"], dtype=np.float32).reshape(-1)
        if got.size != 1:
            return Check(False, math.inf, math.inf, 0.0, f"expected one value, got {got.size}")
        value = float(got[0])
        want = reference["result"]
        err = abs(value - want) if math.isfinite(value) else math.inf
        rel = err / abs(want) if want else err
        exact = p["op"] in ("min", "max") or p["data"] == "integer"
        if exact:
            want32 = float(np.float32(want))
            ok = math.isfinite(value) and value == want32
            return Check(ok, err, rel, 0.0, "bit-exact" if ok else f"got {value!r}, want {want32!r}")
        chain = (context or {}).get("serial_chain", p["n"])
        if self.trait(cell, "compensated"):
            # Sum2's bound (Ogita, Rump & Oishi 2005, Prop. 4.5): |res - s| <= u|s| + gamma_k^2 sum|x|,
            # k the longest chain of TwoSums; u|s| again for the last rounding of sum + error
            unit = 2.0**-24
            gamma = chain * unit / (1 - chain * unit)
            tol = 2 * unit * abs(want) + gamma**2 * reference["magnitude"]
            ok = math.isfinite(value) and err <= tol
            return Check(ok, err, rel, tol, f"compensated, chain {chain}")
        tol = (math.ceil(math.log2(max(p["n"], 2))) + chain + 2) * 2.0**-24 * reference["magnitude"]
        tol += abs(want) * 2.0**-24  # the float32 rounding of the result itself
        ok = math.isfinite(value) and err <= tol
        return Check(ok, err, rel, tol, f"serial chain {chain}")

    def traffic(self, cell: Cell) -> Traffic:
        n, vectors = cell.p["n"], 2 if cell.p["op"] == "dot" else 1
        return Traffic(bytes_read=4 * n * vectors, bytes_written=4, flops=n * vectors, kind="read")

    def invalid(self, cell: Cell) -> str | None:
        extra = cell.p.get("local_extra", 0)
        if extra % 4:
            return f"local_extra={extra} is not a whole number of 4-byte words"
        if extra and cell.device == WARP_CPU:
            return WARP_CPU_NO_SHARED
        return None


# The local_extra axis (the occupancy experiment's third axis, beside local_size and items_per_thread):
# pad memory each work-group reserves on top of what the reduction needs. Over the device's local
# memory it is a skip at setup, before anything is built (as every local-memory limit here is).
WARP_CPU = "warp:cpu"
WARP_CPU_NO_SHARED = ("warp:cpu runs each work-group as one thread, its tiles in a fixed 256 KiB block per "
                      "thread: extra shared memory per group limits no occupancy there (local_extra=0 runs)")


def local_extra_words(cell: Cell) -> int:
    """Floats of pad the cell's work-groups reserve (0 for variants without the axis)."""
    return cell.p.get("local_extra", 0) // 4


def require_local_memory(cell: Cell, scratch: int, limit: int | None, what: str) -> int:
    """Local bytes per work-group (the reduction's `scratch` plus the local_extra pad), or a Skip
    naming both parts when they exceed the device's `limit` (`what` names the limit)."""
    extra = cell.p.get("local_extra", 0)
    need = scratch + extra
    if limit is not None and need > limit:
        raise Skip(f"{cell.variant} with local_extra={extra} needs {need} bytes of local memory per work-group "
                   f"({scratch} for the reduction + {extra} extra); {what} is {limit}")
    return need


def cancelling(n: int, rng: np.random.Generator) -> np.ndarray:
    """Values in [0, 1) with pairs +b, -b (b ~ 1e8) at random places: the b cancel exactly, but a
    plain float32 sum drops the small values into the big ones' rounding (ulp(1e8) = 8). Random
    places rather than a fixed period, so that no stride of a strided walk sees only big values."""
    x = rng.random(n, dtype=np.float32)
    pairs = n // 4
    big = (rng.random(pairs) * 1e8 + 0.5e8).astype(np.float32)
    places = rng.permutation(n)[: 2 * pairs]
    x[places[:pairs]] = big
    x[places[pairs:]] = -big
    return x


def integer_bound(n: int, op: str) -> int:
    """Largest |x| for which every partial sum of n terms stays exactly representable."""
    limit = (2**24 - 1) // n
    return math.isqrt(limit) if op == "dot" else limit


WORKLOAD = Reduce(
    "reduce",
    "sum, min, max and dot of float32 vectors",
    AXES,
    problem_axes=("n", "op", "data", "host_memory"),
    variants=VARIANTS,
    input_axes=("n", "op", "data"),
    readout=Readout(pivots=("access", "finish", "vector_width"), contrast="access", contrast_where={"op": "sum"},
                    accuracy_where={"data": "cancelling"}),
    order=10,
)
