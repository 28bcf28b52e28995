"""`softmax`: row-wise softmax of an R x C float32 matrix (row-major), y[r, j] = exp(x[r, j] - m_r) / s_r
with m_r = max_j x[r, j] and s_r = sum_j exp(x[r, j] - m_r), for any R, C >= 1.

Subtracting the row maximum first keeps every exp argument <= 0, so no exp overflows float32 (a
plain exp(x) does from x > 88.7) and the largest term of every sum is exactly exp(0) = 1. The
variants differ in how they find m_r and s_r:

- three-pass: a max loop over the row, a loop summing exp(x - m), a loop writing exp(x - m) / s;
- online (Milakov & Gimelshein 2018, "Online normalizer calculation for softmax"): one loop keeps a
  running max m and a running sum d rescaled whenever m grows, d <- d exp(m_old - m_new) +
  exp(x - m_new); partial (m, d) pairs of several work-items merge by the same rule; then the
  normalising loop. The row is read twice instead of three times.

The `mapping` axis says who owns a row: `group`, a work-group whose work-items stride over the
row's columns and combine their partial results by a tree in local/shared memory; `item`, one
work-item walking its whole row alone (no barriers; neighbouring work-items read rows C apart).

Data (role `data`): `normal`, standard-normal logits; `large`, each row shifted by +-[200, 10^4]
with a spread of 8 standard deviations (every value past 88, where a naive exp overflows, or far
below -88, where it underflows); `extreme`, rows cycling through four patterns: every value equal
(y = 1/C), values spread over +-3.4e38 (x - m overflows to -inf, whose exp is 0), one value 0 among
values in [-10^4, -100] (underflowing terms), and subnormal values. No input is inf or NaN.

Reference: float64 NumPy with the maximum subtracted, stored rounded to float32 (u/2 relative).

Tolerance. With u = 2^-24, t_i = x_i - m (<= 0) and y_i the reference, every output must satisfy

    |y'_i - y_i| <= y_i u (P |t_i| + P W + 2 E (1 + k_r) + 2 k_r + k_s + 2 N + 4) + 2^-125

- P = 1 + 2 a: the rounding of x_i - m moves exp's argument by u |t_i|, so exp's value by that
  relative amount, plus, where exp's error grows with its argument by a ulp per unit of |x|, 2 a u
  per unit of |t_i| (GLSL: a = 2);
  in the online recurrence the arguments of a term's successive rescales add up to t_i, so the
  same P |t_i| covers them;
- W = sum_i y_i |t_i| (per row, from the reference): what the terms' P |t_i| errors do to the sum;
- E: exp's error in ulps at argument 0 (1 ulp <= 2u): 3 for OpenCL's exp (full profile; not
  native_exp, whose error is implementation-defined), 3 (+ 2 |x|) for GLSL's (the GLSL spec's
  bound), 3 for Warp's (CUDA's expf is 2, the CPU's libm about 1), 4 for the libraries
  (NumPy's SIMD float32 exp is documented at 2.52);
- k_r: the longest chain of rescales d exp(m_old - m_new) any term passes through (0 for
  three-pass; for online, the elements a work-item folds plus the levels of the merge tree), each
  one more exp and one multiply;
- k_s: the longest chain of additions in the row sum (the serial run inside a work-item plus the
  tree across the group; the library calls' order is their own, so k_s = C for them);
- N = 3: the normalisation, a reciprocal (OpenCL's and GLSL's division is 2.5 ulp) and a multiply;
- 4: the reference's float32 rounding and second-order terms;
- 2^-125: an absolute floor for the terms whose exp is subnormal (or flushed to zero) on the device,
  where no relative bound holds.

Every output must be finite and every row must sum to 1 within the sum of its elements'
tolerances (implied by the per-element bound, checked and reported on its own).
"""

from __future__ import annotations

import math

import numpy as np

from gpgpu.workloads.axes import Axis
from gpgpu.workloads.common import host_memory_axis
from gpgpu.workloads.spec import Cell, Check, Readout, Traffic, Variant, Work, Workload

U = 2.0**-24
FLOOR = 2.0**-125  # absolute: subnormal (or flushed) terms
NORMALIZE_ULPS = 3  # reciprocal (2.5 ulp) and multiply (0.5 ulp)
SLACK = 4  # the reference's float32 rounding and second-order terms, in u
LIBRARY_EXP_ULPS = 4
FLOPS_PER_ELEMENT = 5  # max, subtract, exp (counted as one), add, multiply
CHECK_ELEMENTS = 1 << 21  # elements checked at a time: no full-size float64 copies
LARGE_SHIFT = (200.0, 1.0e4)
LARGE_SPREAD = 8.0

AXES = [
    Axis("rows", "count", (2**12,), minimum=1, maximum=2**24, help="rows R (any R >= 1)"),
    Axis("cols", "count", (2**10,), minimum=1, maximum=2**20, help="columns C: the softmax length (any C >= 1)"),
    Axis("data", "str", ("normal",), choices=("normal", "large", "extreme"), role="data",
         help="normal: standard-normal logits; large: rows shifted by +-[200, 1e4] (past exp's overflow); "
              "extreme: equal rows, values over +-3.4e38, underflowing terms, subnormals"),
    host_memory_axis(),
    Axis("local_size", "int", (256,), minimum=1, maximum=1024, role="launch",
         help="work-group size (mapping=group: work-items sharing one row; item: rows per group)"),
    Axis("mapping", "str", ("group",), choices=("group", "item"), role="memory",
         help="group: a work-group per row, combined in local memory; item: a work-item per row"),
]

KERNEL_AXES = ("local_size", "mapping")
VARIANTS = [
    Variant("three-pass", "a max loop, a sum-of-exp loop and a normalising loop over the row (read three "
            "times)", KERNEL_AXES),
    Variant("online", "Milakov & Gimelshein 2018: one loop keeps a running max and a running sum rescaled as "
            "the max grows, partial pairs merged by the same rule, then the normalising loop (read twice)",
            KERNEL_AXES, traits=frozenset({"online"})),
    Variant("library", "float32 x - max, exp, / sum: NumPy, jax.nn.softmax under jit, CuPy", baseline=True),
]


class Softmax(Workload):
    def make_inputs(self, params: dict, rng: np.random.Generator) -> dict[str, np.ndarray]:
        shape = (params["rows"], params["cols"])
        if params["data"] == "large":
            return {"x": large_logits(shape, rng)}
        if params["data"] == "extreme":
            return {"x": extreme_logits(shape, rng)}
        return {"x": rng.standard_normal(shape, dtype=np.float32)}

    def reference(self, params: dict, inputs: dict) -> dict:
        x = inputs["x"]
        y = np.empty(x.shape, np.float32)
        row_max = x.max(axis=1).astype(np.float64)
        weight = np.empty(x.shape[0], np.float64)
        for rows in row_chunks(x.shape):
            t = x[rows].astype(np.float64) - row_max[rows, None]
            e = np.exp(t)
            yr = e / e.sum(axis=1, keepdims=True)
            y[rows] = yr
            weight[rows] = (yr * -t).sum(axis=1)
        return {"y": y, "row_max": row_max, "weight": weight}

    def check(self, cell: Cell, inputs: dict, reference: dict, outputs: dict,
              context: dict | None = None) -> Check:
        got = np.asarray(outputs["y"])
        x = inputs["x"]
        if got.shape != x.shape or got.dtype != np.float32:
            return Check(False, math.inf, math.inf, 0.0, f"got {got.dtype} {got.shape}, want float32 {x.shape}")
        return check_rows(x, got, reference, Bound.of(cell.p["cols"], context or {}))

    def traffic(self, cell: Cell) -> Traffic:
        """Compulsory: the matrix read once and written once; 5 flops an element (exp as one)."""
        elements = cell.p["rows"] * cell.p["cols"]
        return Traffic(4 * elements, 4 * elements, FLOPS_PER_ELEMENT * elements, kind="copy")

    def work(self, cell: Cell) -> Work:
        return Work(cell.p["rows"] * cell.p["cols"], "elements")


def large_logits(shape: tuple[int, int], rng: np.random.Generator) -> np.ndarray:
    """Rows shifted by +-[200, 1e4]: a row's values lie within ~50 of its shift, so its softmax is
    that of the spread, while exp(x) alone overflows (or underflows) for every value."""
    shift = rng.uniform(*LARGE_SHIFT, size=(shape[0], 1)) * rng.choice([-1.0, 1.0], size=(shape[0], 1))
    return (shift + LARGE_SPREAD * rng.standard_normal(shape)).astype(np.float32)


def extreme_logits(shape: tuple[int, int], rng: np.random.Generator) -> np.ndarray:
    """Row r takes pattern r % 4: all equal; spread over +-3.4e38; one 0 among [-1e4, -100];
    subnormals."""
    rows, cols = shape
    top = float(np.finfo(np.float32).max)
    patterns = [
        lambda n: np.broadcast_to(rng.uniform(-1e30, 1e30, size=(n, 1)), (n, cols)),
        lambda n: rng.uniform(-top, top, size=(n, cols)),
        lambda n: dominant(n, cols, rng),
        lambda n: rng.uniform(-1.0, 1.0, size=(n, cols)) * 2.0**-130,
    ]
    x = np.empty(shape, np.float32)
    for k, pattern in enumerate(patterns):
        picked = x[k::4]
        picked[:] = pattern(picked.shape[0])
    return x


def dominant(n: int, cols: int, rng: np.random.Generator) -> np.ndarray:
    """One value 0 per row among values in [-1e4, -100]: the others' exps underflow."""
    x = rng.uniform(-1e4, -100.0, size=(n, cols))
    x[np.arange(n), rng.integers(0, cols, n)] = 0.0
    return x


def row_chunks(shape: tuple[int, int]):
    """Slices of whole rows of about CHECK_ELEMENTS elements."""
    rows, cols = shape
    step = max(1, CHECK_ELEMENTS // max(cols, 1))
    for start in range(0, rows, step):
        yield slice(start, min(start + step, rows))


class Bound:
    """The per-element tolerance of the module docstring, in units of u: P |t_i| + P W + constant."""

    def __init__(self, per_arg: float, constant: float, detail: str):
        self.per_arg, self.constant, self.detail = per_arg, constant, detail

    @classmethod
    def of(cls, cols: int, context: dict) -> "Bound":
        exp_ulps = context.get("exp_ulps", LIBRARY_EXP_ULPS)
        per_arg_ulps = context.get("exp_ulps_per_arg", 0)
        sums = context.get("serial_chain", cols)
        rescales = context.get("rescale_chain", 0)
        per_arg = 1 + 2 * per_arg_ulps
        constant = 2 * exp_ulps * (1 + rescales) + 2 * rescales + sums + 2 * NORMALIZE_ULPS + SLACK
        detail = (f"exp {exp_ulps} ulp" + (f" + {per_arg_ulps}|x|" if per_arg_ulps else "")
                  + f", sum chain {sums}, rescale chain {rescales}")
        return cls(per_arg, constant, detail)

    def tolerance(self, y: np.ndarray, t: np.ndarray, weight: np.ndarray) -> np.ndarray:
        units = self.per_arg * (np.abs(t) + weight[:, None]) + self.constant
        return y * units * U + FLOOR


def check_rows(x: np.ndarray, got: np.ndarray, reference: dict, bound: Bound) -> Check:
    """Every element against its bound, every row's sum against the sum of its bounds, a chunk of
    rows at a time; reports the worst element."""
    worst = {"ratio": 0.0, "err": 0.0, "tol": 0.0, "at": (0, 0)}
    bad, bad_rows, worst_sum, squares, norm = 0, 0, 0.0, 0.0, 0.0
    for rows in row_chunks(x.shape):
        g = got[rows].astype(np.float64)
        if not np.all(np.isfinite(g)):
            r, c = np.argwhere(~np.isfinite(g))[0]
            return Check(False, math.inf, math.inf, 0.0, f"non-finite output at [{rows.start + r}, {c}]: {g[r, c]}")
        want = reference["y"][rows].astype(np.float64)
        t = x[rows].astype(np.float64) - reference["row_max"][rows, None]
        tol = bound.tolerance(want, t, reference["weight"][rows])
        err = np.abs(g - want)
        ratio = err / tol
        bad += int(np.count_nonzero(ratio > 1))
        at = np.unravel_index(int(np.argmax(ratio)), ratio.shape)
        if ratio[at] >= worst["ratio"]:
            worst = {"ratio": float(ratio[at]), "err": float(err[at]), "tol": float(tol[at]),
                     "at": (rows.start + int(at[0]), int(at[1]))}
        off_one = np.abs(g.sum(axis=1) - 1.0)
        bad_rows += int(np.count_nonzero(off_one > tol.sum(axis=1)))
        worst_sum = max(worst_sum, float(off_one.max()))
        squares += float((err**2).sum())
        norm += float((want**2).sum())
    rel = math.sqrt(squares / norm) if norm > 0 else math.sqrt(squares)
    detail = (f"{bound.detail}; worst at {list(worst['at'])}: error {worst['err']:.3g} against {worst['tol']:.3g}; "
              f"row sums within {worst_sum:.3g} of 1" + (f"; {bad} values out of bound" if bad else "")
              + (f"; {bad_rows} row sums out of bound" if bad_rows else ""))
    return Check(bad == 0 and bad_rows == 0, worst["err"], rel, worst["tol"], detail)


WORKLOAD = Softmax(
    "softmax",
    "row-wise softmax of an R x C float32 matrix, any shape",
    AXES,
    problem_axes=("rows", "cols", "data", "host_memory"),
    variants=VARIANTS,
    input_axes=("rows", "cols", "data"),
    readout=Readout(pivots=("mapping",), table_pivot="mapping", contrast="mapping",
                    accuracy_where={"data": "large"}),
    order=80,
)
