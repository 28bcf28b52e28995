"""`scan`: exclusive prefix sum, out[i] = x[0] + ... + x[i-1] (out[0] = 0), of any length n >= 1.

data=normal: standard-normal float32. data=integer: uint32 counts 0..15 (what a counting sort
scans): every order of summation gives the same bits, so the result must equal the reference
exactly (uint32 arithmetic, exact while 15 n < 2^32, i.e. for every n this workload takes).

Tolerance (normal data). Every variant computes out[i] as a sum of x[0..i-1] through some tree of
float32 additions; if no path from an input to out[i] passes more than `chain` additions, the
error is at most gamma_chain * S_i with S_i = |x[0]| + ... + |x[i-1]| and gamma_k = k u / (1 - k u),
u = 2^-24 (Higham, Accuracy and Stability of Numerical Algorithms, 4.2). The check allows

    |out[i] - ref[i]| <= (chain + 2) * 2^-24 * S_i   for every i,

each variant stating its chain: the serial run inside a work-item, the tree across the group,
one add per level of a multi-level scan, and, for the single-pass decoupled look-back, the chain of
block prefixes (up to one add per block before it); library calls whose order is their own are
bounded by the serial chain n.
"""

from __future__ import annotations

import math

import numpy as np

from gpgpu.workloads.axes import Axis
from gpgpu.workloads.common import host_memory_axis
from gpgpu.workloads.spec import Cell, Check, Readout, Traffic, Variant, Workload

MAX_INTEGER = 15  # data=integer draws 0..15: 15 * 2^28 < 2^32, so uint32 never wraps
CHECK_CHUNK = 1 << 22  # elements checked at a time: no full-length float64 copy of the output

AXES = [
    Axis("n", "count", (2**20,), minimum=1, maximum=2**28, help="elements (any n >= 1)"),
    Axis("data", "str", ("normal",), choices=("normal", "integer"), role="data",
         help="normal: standard-normal float32; integer: uint32 counts 0..15, exact"),
    host_memory_axis(),
    Axis("local_size", "int", (256,), minimum=1, maximum=1024, role="launch",
         help="work-group size (a power of two for the tree scans)"),
    Axis("items_per_thread", "int", (8,), minimum=1, maximum=1024, role="launch",
         help="consecutive elements each work-item scans in registers (a block is local_size x items)"),
]

LAUNCH = ("local_size", "items_per_thread")
VARIANTS = [
    Variant("blelloch-local", "work-efficient (Blelloch) tree in local/shared memory over blocks of "
            "local_size x items elements, then the block sums scanned the same way and added back "
            "(three phases, as many levels as n needs)", LAUNCH, traits=frozenset({"local"})),
    Variant("subgroup", "the blocks of blelloch-local, with the group's tree replaced by subgroup / "
            "warp-shuffle scans (cl_khr_subgroups or NVIDIA PTX shuffles, GL_KHR_shader_subgroup, "
            "Warp's tile_scan)", LAUNCH),
    Variant("decoupled-lookback", "single pass (Merrill & Garland 2016): each block scans itself, "
            "publishes its aggregate, and finds its prefix by looking back over the blocks before it",
            LAUNCH, traits=frozenset({"single-pass", "local"})),
    Variant("chunked", "no local memory: each work-item sums its contiguous chunk, the chunk sums are "
            "scanned the same way, then each work-item scans its chunk from its offset (the CPU's "
            "pattern)", LAUNCH),
    Variant("library", "the library call: numpy.cumsum, jax.numpy.cumsum, cupy.cumsum (CUB), "
            "warp.utils.array_scan", baseline=True),
]


class Scan(Workload):
    def make_inputs(self, params: dict, rng: np.random.Generator) -> dict[str, np.ndarray]:
        n = params["n"]
        if params["data"] == "integer":
            return {"x": rng.integers(0, MAX_INTEGER + 1, n, dtype=np.uint32)}
        return {"x": rng.standard_normal(n, dtype=np.float32)}

    def reference(self, params: dict, inputs: dict) -> dict:
        x = inputs["x"]
        if x.dtype == np.uint32:
            exact = np.concatenate([[0], np.cumsum(x[:-1], dtype=np.uint64)])
            return {"out": exact.astype(np.uint32)}
        # float64 running sums: error ~n 1e-16 relative, far inside any float32 bound. The
        # magnitudes S_i only scale the tolerance, so float32 holds them.
        return {"out": exclusive_float64(x), "magnitude": exclusive_float64(np.abs(x)).astype(np.float32)}

    def check(self, cell: Cell, inputs: dict, reference: dict, outputs: dict,
              context: dict | None = None) -> Check:
        got = np.asarray(outputs["out"]).reshape(-1)
        want = reference["out"]
        if got.size != want.size:
            return Check(False, math.inf, math.inf, 0.0, f"{got.size} values, want {want.size}")
        if got.dtype != inputs["x"].dtype:
            return Check(False, math.inf, math.inf, 0.0, f"stored as {got.dtype}, want {inputs['x'].dtype}")
        if got.dtype == np.uint32:
            wrong = np.flatnonzero(got != want)
            if wrong.size:
                i = int(wrong[0])
                return Check(False, float(abs(int(got[i]) - int(want[i]))), math.inf, 0.0,
                             f"{wrong.size} values differ, first at {i}: got {got[i]}, want {want[i]}")
            return Check(True, 0.0, 0.0, 0.0, "exact")
        chain = (context or {}).get("serial_chain", cell.p["n"])
        return _float_check(got, want, reference["magnitude"], chain)

    def traffic(self, cell: Cell) -> Traffic:
        """Compulsory traffic: the input read once, the output written once; one add a value."""
        n = cell.p["n"]
        return Traffic(bytes_read=4 * n, bytes_written=4 * n, flops=n, kind="copy")


def exclusive_float64(x: np.ndarray) -> np.ndarray:
    """out[i] = x[0] + ... + x[i-1] in float64."""
    out = np.empty(x.size, np.float64)
    out[0] = 0.0
    np.cumsum(x[:-1], dtype=np.float64, out=out[1:])
    return out


def _float_check(got: np.ndarray, want: np.ndarray, magnitude: np.ndarray, chain: int) -> Check:
    """The per-element bound, checked a chunk at a time; reports the worst element."""
    unit = (chain + 2) * 2.0**-24
    worst_ratio, worst_err, worst_tol, worst_at, bad, squares, norm = 0.0, 0.0, 0.0, 0, 0, 0.0, 0.0
    for start in range(0, got.size, CHECK_CHUNK):
        g = got[start:start + CHECK_CHUNK].astype(np.float64)
        w = want[start:start + CHECK_CHUNK]
        if not np.all(np.isfinite(g)):
            i = start + int(np.flatnonzero(~np.isfinite(g))[0])
            return Check(False, math.inf, math.inf, 0.0, f"non-finite value at {i}: {got[i]}")
        err = np.abs(g - w)
        tol = unit * magnitude[start:start + CHECK_CHUNK] + 2.0**-24 * np.abs(w)
        ratio = np.divide(err, tol, out=np.where(err > 0, np.inf, 0.0), where=tol > 0)
        bad += int(np.count_nonzero(ratio > 1))
        at = int(np.argmax(ratio))
        if ratio[at] >= worst_ratio:
            worst_ratio, worst_err, worst_tol, worst_at = float(ratio[at]), float(err[at]), float(tol[at]), start + at
        squares += float((err ** 2).sum())
        norm += float((w ** 2).sum())
    rel = math.sqrt(squares / norm) if norm > 0 else math.sqrt(squares)
    detail = (f"serial chain {chain}; worst at {worst_at}: error {worst_err:.3g} against {worst_tol:.3g}"
              + (f"; {bad} values out of bound" if bad else ""))
    return Check(bad == 0, worst_err, rel, worst_tol, detail)


WORKLOAD = Scan(
    "scan",
    "exclusive prefix sum of float32 or uint32 values, any length",
    AXES,
    problem_axes=("n", "data", "host_memory"),
    variants=VARIANTS,
    input_axes=("n", "data"),
    readout=Readout(pivots=("items_per_thread",)),
    order=20,
)
