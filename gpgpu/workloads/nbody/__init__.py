"""`nbody`: one step of all-pairs softened gravity (GPU Gems 3 ch. 31, Nyland, Harris & Prins 2007;
the CUDA `nbody` sample), for any number of bodies n >= 1.

One cell is one step. Every body i gathers its acceleration from every body j (itself included: its
own term is exactly zero),

    r = x_j - x_i,   d2 = r.r + eps^2,   inv = rsqrt(d2),   a_i += m_j inv^3 r,

and is then advanced by semi-implicit (symplectic) Euler into a second pair of buffers:
v' = v + a dt, x' = x + v' dt. Positions are float4 with the mass in w, velocities float4 (w = 0,
copied): the 16-byte layout every API reads alike (vec3 strides differ). G = 1, eps = 0.1 and
dt = 0.016 (the CUDA sample's demo softening and step) are fixed constants of the spec; the kernels
take them as the float32 values the reference uses.

Work is counted the GPU Gems / CUDA-sample way: 20 flops per interaction, n^2 interactions per step
(whatever the hardware really issues: 3 subtractions, 3 multiply-adds and the softening for d2, the
rsqrt, 3 multiplies for m inv^3, 3 multiply-adds into a). A cell's GFLOP/s divided by 20 is its
rate in G interactions/s; `launch_shape["interactions"]` stores n^2 beside it.

Initial condition (seeded NumPy, identical for every backend, never a device RNG): the spherical
shell of Warp's tile n-body example, radii uniform in [0.9625, 1.54] on uniformly drawn directions,
here with unit total mass (m = 1/n each, so the field does not grow with n) and a rigid rotation
v = omega y x r about y (up in `gpgpu simulate`'s frames), omega = 0.5, below the circular speed:
the shell falls in and flattens into a spinning disk.

Reference: float64 NumPy brute force on the float32 inputs. Past n = CHECK_ALL the reference is
drawn for CHECK_SAMPLE bodies only (the first and last EDGE, so the tail's bodies among them, and the
rest a seeded draw), so that 2^18 bodies check in seconds; every body is still checked finite, its mass and
velocity w unchanged, and its x' consistent with its own v': |x' - (x + v' dt)| <= 2 u (|x'| + dt |v'|).

Tolerance. Per interaction every float32 operation rounds once (relative error u = 2^-24): r (1 u),
d2 (6 u, all terms positive), rsqrt (e ulp <= 2 e u, plus half of d2's), inv^3 (3x that, plus 2 u), the
mass and r products (2 u): each term t_j = m_j inv^3 r_c is within (14 + 6 e) u |t_j| of exact;
e = 2 (OpenCL rsqrt and GLSL inversesqrt are specified to 2 ulp, CUDA rsqrtf is 2 ulp, 1/sqrt is
1.5, and the Newton rsqrt of the `rsqrt=newton` axis measures 1.2 ulp), so TERM_ULPS = 26, rounded up
to 32 for contraction into fused multiply-adds. Summing the terms through any tree whose longest
serial chain is `chain` additions adds gamma_chain (Higham 4.2), so per body i and component c

    |a - a_ref| <= (32 + chain) u S,   S = sum_j |m_j inv^3 r_c|   (the reference's magnitudes)

with chain = n for every variant here (one serial accumulator per body, in j order; a library's
order is its own, and no tree is deeper than n). The step then rounds twice more in each of
v' = v + a dt and x' = x + v' dt:

    |v' - v'_ref| <= dt tol_a + 2 u (|v'| + dt |a|),   |x' - x'_ref| <= dt tol_v + 2 u (|x'| + dt |v'|).

The bound is worst case: measured errors sit near sqrt(n) u S, far inside it. Variant.tolerance is
a floor relative to max |ref| of each output, for a path coarser than float32 (none needs one here).
"""

from __future__ import annotations

import math

import numpy as np

from gpgpu.workloads.axes import Axis
from gpgpu.workloads.spec import Cell, Check, Readout, Traffic, Variant, Work, Workload

SOFTENING = 0.1
EPS2 = float(np.float32(SOFTENING * SOFTENING))  # the float32 value every kernel adds
DT = float(np.float32(0.016))
SHELL = (0.9625, 1.54)  # inner and outer radius of the initial shell
OMEGA = 0.5  # rotation of the initial shell about y
FLOPS_PER_INTERACTION = 20
TERM_ULPS = 32  # one interaction's rounding, in units of u (see the module docstring)
U = 2.0**-24
CHECK_ALL = 4096  # up to here every body is checked against the reference
CHECK_SAMPLE = 1024  # bodies checked beyond it
EDGE = 128  # of them, the first and last EDGE bodies (the tail)
REFERENCE_ELEMENTS = 1 << 21  # float64 pair values the reference holds at a time

AXES = [
    Axis("n", "count", (4096,), minimum=1, maximum=2**22, help="bodies (any n >= 1)"),
    Axis("local_size", "int", (64,), minimum=1, maximum=1024, role="launch",
         help="work-group size; the tiled variants' tile holds local_size bodies"),
    Axis("bodies_per_item", "int", (4,), minimum=1, maximum=16, role="launch",
         help="bodies each work-item integrates (held as one vector: 1, 2, 4, 8 or 16)"),
    Axis("unroll", "int", (4,), minimum=1, maximum=256, role="launch",
         help="interactions per trip of the inner tile loop (a divisor of local_size)"),
    Axis("rsqrt", "str", ("builtin",), choices=("builtin", "newton"), role="launch",
         help="builtin: the language's rsqrt (a hardware unit on GPUs, sqrt + divide on x86); "
              "newton: a bit-trick seed and two Newton steps on the FMA pipes (1.2 ulp)"),
]

KERNEL_AXES = ("local_size", "rsqrt")
VARIANTS = [
    Variant("naive", "each work-item loops over every body j, reading it from global memory (caches only)",
            KERNEL_AXES),
    Variant("tiled-local", "GPU Gems 3: each work-group stages local_size bodies in local/shared memory, "
            "barrier, every work-item loops over the tile; the tail tile padded with massless bodies",
            KERNEL_AXES, traits=frozenset({"local"})),
    Variant("tiled-unrolled", "tiled-local with the tile loop unrolled and bodies_per_item bodies per "
            "work-item held in one vector (each staged body used that many times: register blocking)",
            ("local_size", "bodies_per_item", "unroll", "rsqrt"), traits=frozenset({"local", "unrolled"})),
    Variant("library", "vectorised all-pairs in float32, chunked over i so memory stays bounded: NumPy "
            "broadcasting, jax.jit, CuPy", baseline=True),
]


class NBody(Workload):
    def make_inputs(self, params: dict, rng: np.random.Generator) -> dict[str, np.ndarray]:
        return initial_state(params["n"], rng)

    def reference(self, params: dict, inputs: dict) -> dict:
        n = params["n"]
        index = check_index(n)
        a, s = accelerations(inputs["x"], index)
        x = inputs["x"][index, :3].astype(np.float64)
        v = inputs["v"][index, :3].astype(np.float64)
        v1 = v + a * DT
        x1 = x + v1 * DT
        return {"index": index, "a": a, "magnitude": s, "v": v1, "x": x1}

    def check(self, cell: Cell, inputs: dict, reference: dict, outputs: dict,
              context: dict | None = None) -> Check:
        chain = (context or {}).get("serial_chain", cell.p["n"])
        floor = self.variant(cell.variant).tolerance
        return check_step(inputs, reference, outputs, chain, floor)

    def traffic(self, cell: Cell) -> Traffic:
        """Compulsory: positions and velocities read once and written once (4 float4 per body);
        20 flops per interaction."""
        n = cell.p["n"]
        return Traffic(bytes_read=32 * n, bytes_written=32 * n, flops=FLOPS_PER_INTERACTION * n * n, kind="fma")

    def work(self, cell: Cell) -> Work:
        """Interactions per step, n^2 (the CUDA sample's figure of merit)."""
        return Work(cell.p["n"] ** 2, "interactions")


def initial_state(n: int, rng: np.random.Generator) -> dict[str, np.ndarray]:
    """The rotating shell: float32 (n, 4) positions (mass in w) and velocities (w = 0)."""
    phi = np.arccos(1.0 - 2.0 * rng.uniform(size=n))
    theta = rng.uniform(0.0, 2.0 * np.pi, size=n)
    radius = SHELL[0] + (SHELL[1] - SHELL[0]) * rng.uniform(size=n)
    x = np.empty((n, 4), np.float32)
    x[:, 0] = radius * np.cos(theta) * np.sin(phi)
    x[:, 1] = radius * np.sin(theta) * np.sin(phi)
    x[:, 2] = radius * np.cos(phi)
    x[:, 3] = 1.0 / n
    v = np.zeros((n, 4), np.float32)
    v[:, 0] = OMEGA * x[:, 2]  # omega y x r = omega (z, 0, -x)
    v[:, 2] = -OMEGA * x[:, 0]
    return {"x": x, "v": v}


def check_index(n: int) -> np.ndarray:
    """The bodies the reference is drawn for: all of them up to CHECK_ALL, else the first and
    last EDGE and a seeded draw of the rest (sorted, distinct)."""
    if n <= CHECK_ALL:
        return np.arange(n)
    middle = np.random.default_rng(n).choice(np.arange(EDGE, n - EDGE), CHECK_SAMPLE - 2 * EDGE, replace=False)
    return np.sort(np.concatenate([np.arange(EDGE), middle, np.arange(n - EDGE, n)]))


def accelerations(x: np.ndarray, index: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """float64 accelerations of bodies `index` (all by default) from every body, and the
    magnitudes S = sum_j |m_j inv^3 r_c| the tolerance scales with; rows in chunks."""
    n = x.shape[0]
    index = np.arange(n) if index is None else index
    cols = [np.ascontiguousarray(x[:, k], np.float64) for k in range(3)]
    mass = x[:, 3].astype(np.float64)
    a = np.empty((index.size, 3))
    s = np.empty((index.size, 3))
    rows = max(1, REFERENCE_ELEMENTS // max(n, 1))
    for start in range(0, index.size, rows):
        i = index[start:start + rows]
        r = [col[None, :] - col[i, None] for col in cols]  # (rows, n) each
        d2 = r[0] * r[0] + r[1] * r[1] + r[2] * r[2] + EPS2
        w = mass[None, :] / (d2 * np.sqrt(d2))
        for k in range(3):
            a[start:start + i.size, k] = np.einsum("ij,ij->i", w, r[k])
            s[start:start + i.size, k] = np.einsum("ij,ij->i", w, np.abs(r[k]))
    return a, s


def potential_energy(x: np.ndarray) -> float:
    """The softened potential -sum_{i<j} m_i m_j / sqrt(r^2 + eps^2) (float64): the potential whose
    gradient the kernels integrate, for energy checks of a simulation."""
    pos = x[:, :3].astype(np.float64)
    mass = x[:, 3].astype(np.float64)
    n = pos.shape[0]
    total = 0.0
    rows = max(1, REFERENCE_ELEMENTS // max(n, 1))
    for start in range(0, n, rows):
        stop = min(start + rows, n)
        r = pos[None, :, :] - pos[start:stop, None, :]
        inv = 1.0 / np.sqrt(np.einsum("ijk,ijk->ij", r, r) + EPS2)
        inv[np.arange(stop - start), np.arange(start, stop)] = 0.0  # no self-energy
        total -= 0.5 * float(mass[start:stop] @ inv @ mass)
    return total


def kinetic_energy(x: np.ndarray, v: np.ndarray) -> float:
    mass = x[:, 3].astype(np.float64)
    vel = v[:, :3].astype(np.float64)
    return 0.5 * float(mass @ np.einsum("ij,ij->i", vel, vel))


def check_step(inputs: dict, reference: dict, outputs: dict, chain: int, floor: float = 0.0) -> Check:
    """The step against the reference at its bodies, and every body's own consistency."""
    x0, v0 = inputs["x"], inputs["v"]
    n = x0.shape[0]
    got = {}
    for name in ("x", "v"):
        value = np.asarray(outputs[name])
        if value.dtype != np.float32 or value.size != 4 * n:
            return Check(False, math.inf, math.inf, 0.0,
                         f"{name}: {value.dtype} x {value.size}, want float32 x {4 * n} ({n} float4)")
        value = value.reshape(n, 4)
        if not np.all(np.isfinite(value)):
            bad = np.argwhere(~np.isfinite(value))[0]
            return Check(False, math.inf, math.inf, 0.0,
                         f"{name}: non-finite value at body {bad[0]}, component {bad[1]}: {value[tuple(bad)]}")
        got[name] = value
    x1, v1 = got["x"], got["v"]
    moved = np.flatnonzero((x1[:, 3] != x0[:, 3]) | (v1[:, 3] != v0[:, 3]))
    if moved.size:
        i = int(moved[0])
        return Check(False, math.inf, math.inf, 0.0,
                     f"{moved.size} bodies changed mass or velocity w, first {i}: mass {x1[i, 3]} (was {x0[i, 3]}), "
                     f"w {v1[i, 3]} (was {v0[i, 3]})")
    idx = reference["index"]
    tol_a = (TERM_ULPS + chain) * U * reference["magnitude"]
    tol_v = DT * tol_a + 2 * U * (np.abs(reference["v"]) + DT * np.abs(reference["a"]))
    tol_x = DT * tol_v + 2 * U * (np.abs(reference["x"]) + DT * np.abs(reference["v"]))
    rows = []
    for name, want, tol in (("v", reference["v"], tol_v), ("x", reference["x"], tol_x)):
        if floor:
            tol = np.maximum(tol, floor * float(np.abs(want).max(initial=0.0)))
        err = np.abs(got[name][idx, :3].astype(np.float64) - want)
        rows.append((name, err, tol, want))
    # every body: x' must be x + v' dt, rounded (the reference checks the rest at its sample)
    v1_64 = v1[:, :3].astype(np.float64)
    own = np.abs(x1[:, :3].astype(np.float64) - (x0[:, :3].astype(np.float64) + v1_64 * DT))
    own_tol = 2 * U * (np.abs(x1[:, :3]).astype(np.float64) + DT * np.abs(v1_64))
    worst, detail_parts, bad, where = -1.0, [], 0, ""
    worst_err, worst_tol, per_output = 0.0, 0.0, []
    for name, err, tol, _ in rows:
        ratio = np.divide(err, tol, out=np.where(err > 0, np.inf, 0.0), where=tol > 0)
        bad += int(np.count_nonzero(ratio > 1))
        at = np.unravel_index(int(np.argmax(ratio)), ratio.shape)
        per_output.append(f"{name}' {float(ratio[at]):.2g}")
        if ratio[at] > worst:
            worst, worst_err, worst_tol = float(ratio[at]), float(err[at]), float(tol[at])
            where = f"{name}' of body {int(idx[at[0]])} component {'xyz'[at[1]]}"
    own_ratio = np.divide(own, own_tol, out=np.where(own > 0, np.inf, 0.0), where=own_tol > 0)
    own_bad = int(np.count_nonzero(own_ratio > 1))
    if own_bad:
        at = np.unravel_index(int(np.argmax(own_ratio)), own_ratio.shape)
        detail_parts.append(f"{own_bad} values of x' are not x + v' dt, worst body {at[0]} "
                            f"({own[at]:.3g} against {own_tol[at]:.3g})")
    squares = sum(float((err ** 2).sum()) for name, err, _, _ in rows if name == "v")
    norm = float((reference["v"] ** 2).sum())
    rel = math.sqrt(squares / norm) if norm > 0 else math.sqrt(squares)
    checked = "every body" if idx.size == n else f"{idx.size} of {n} bodies"
    detail = (f"serial chain {chain}; {checked} against the reference; worst {where}: error {worst_err:.3g} "
              f"against {worst_tol:.3g}; worst error / bound: {', '.join(per_output)}")
    if bad:
        detail += f"; {bad} values out of bound"
    if detail_parts:
        detail += "; " + "; ".join(detail_parts)
    return Check(bad == 0 and own_bad == 0, worst_err, rel, worst_tol, detail)


WORKLOAD = NBody(
    "nbody",
    "one step of all-pairs softened gravity (GPU Gems 3), float4 bodies, any n",
    AXES,
    problem_axes=("n",),
    variants=VARIANTS,
    input_axes=("n",),
    readout=Readout(pivots=("bodies_per_item", "rsqrt"), contrast="rsqrt"),
    order=60,
)
