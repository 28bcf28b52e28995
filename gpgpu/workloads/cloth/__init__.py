"""`cloth`: the mass-spring cloth of Warp's examples/benchmarks/benchmark_cloth*.py, one frame
(16 substeps of dt = 1/960 s) of a dim x dim grid, from a fixed state, on the device.

The model (grid, springs, pins, gravity g = -9.8, the optional sphere collider) is written down in
gpgpu/workloads/cloth/model.py. A cell starts from the flat cloth advanced START_FRAMES = 4 frames by
the float64 reference (rounded to float32; the same for every seed and backend): the cloth hangs
from its pins, the springs near them are stretched, its middle lies on the sphere when the cell has
one, the rest falls freely. A cell outputs the positions and velocities after `substeps` substeps
(16: one frame, the benchmark's unit of work); its end-to-end time adds the positions' read-back
to the host every frame, as the benchmark's simulate() does. `inputs` may carry a `gravity` (the
tests' force-balance case: 0).

Variants: per-spring scatter with float atomics (Warp's own benchmark kernel), per-particle gather
over a CSR adjacency, the structured-grid stencil (neighbours implicit in (x, y)) and the stencil
with a local-memory tile and its 2-wide halo; the gathers fused (force and integrate in one launch,
the state ping-ponged) or split (a force pass, then an integrate pass); the 16 substeps launched one
by one (`launch=each`) or recorded once and replayed (`launch=replay`: a CUDA graph in Warp, kernels
whose arguments are set once in OpenCL, programs and buffers bound once a frame in GL); the state
as a float4 per particle (`layout=aos`, a GPU's one 16-byte load) or as rows of x, y, z, w
(`layout=soa`, what PoCL vectorises across work-items; llvmpipe measures faster with aos). The
baselines: benchmark_cloth_numpy's formulation (np.add.at scatter, float32; `library`) and the
installed warp package's benchmark_cloth_<api>.py integrators themselves (`warp-example`: NumPy's,
Warp's, CuPy's and jax's, each on its own backend), timed alike; torch's needs a torch backend this
suite does not have (and a CUDA torch does not fit the GPU box's offline bundle).
`xpbd` integrates the same cloth another way (below): its own reference and bound.

Check. Every output must be finite; the inverse masses (x.w) and the pinned particles' positions and
velocities must come back bit for bit. Positions and velocities are compared with the float64
reference run from the same float32 state for the same substeps, with u = 2^-24:

    |x - x_ref| <= tol_x = (X_ULPS N + 4) u X,      X = max(|x_ref|, cloth side)
    |v - v_ref| <= tol_v = OMEGA tol_x + (V_ULPS N + 4) u V,      V = max(|v_ref|, |g| dt)

for N substeps. Why: each substep rounds x + v dt once (u |x| <= u X); the float32 force
evaluation adds errors that reach x only through w f dt^2 (12 springs x ~3 u k_e L0 x w dt^2 ~ 0.08 u
a substep: negligible beside u X); and stiff springs do not amplify a position error (omega dt ~ 0.51
< 2: symplectic Euler keeps it bounded and oscillating), so the errors add up at most linearly:
X_ULPS = 2 allows two roundings of X per substep (the 4 covers the last rounding and the sums).
A position error e_x shows in the velocity at the springs' frequency, e_v ~ omega e_x with
omega_max <= sqrt(2 w sum k_e) = 490 /s (model.py): OMEGA = 500 /s; the velocity's own rounding adds
V_ULPS = 4 roundings of V per substep. Scatter (float atomics in any order) is held to the same bound
(its sums differ in order only), never to bit equality. Measured (tests/test_cloth.py prints them):
positions at 0.1 of tol_x after one substep and after a frame, velocities at ~0.02 of tol_v (the
springs' e_v / e_x is ~60 /s, not 490), on every backend and variant alike.

xpbd (Macklin, Mueller, Chentanez 2016) is another integrator of the same cloth, checked against its
own float64 reference (model.xpbd_substep64, the same colour order): per substep v += g dt, p = x +
v dt (moving particles), then each spring as a distance constraint C = |p_i - p_j| - L0 with
compliance alpha = 1/k_e (alpha_tilde = alpha / dt^2 = 921.6), one Gauss-Seidel iteration a substep
(lambda starts at 0 each substep, so dlambda = -C / (w_i + w_j + alpha_tilde) and no lambda is
kept), p_i += w_i dlambda n, p_j -= w_j dlambda n, then the sphere projects p, and v = (p - x) 960,
x = p. No damping (k_d unused). The springs are coloured (model.colouring: 16 colours by spring
family and the parity of its start, mod 2 or mod 4 for bend), one launch per colour in a fixed
order, the predict and the velocity update one launch each: within a colour no particle is touched
twice, so a colour's result does not depend on the order its springs run in (bit-reproducible), and
the float64 reference doing the colours in the same order computes the same function. With
w alpha_tilde^-1 ~ 0.01 XPBD's single iteration moves a particle by ~ w k_e C dt^2, what the explicit
spring does, but it stays stable at any stiffness.
Its bound: a substep rounds each particle's position at most 14 times (the prediction and up to
12 corrections), each corrections ~1e-3 of X, so the errors are roundings of X with random sign:
their sum has a standard deviation under one ulp <= 2 u X (measured: 2.1 to 2.5 u X after one
substep). The velocity v = (p - x) / dt turns a position error r into r / dt, and the next
position carries it on (x' = 2 p - x, Verlet's form): after N substeps e_v <= sum r_n / dt and
e_x <= sum (N - n + 1) r_n. Adding substep errors of R = XPBD_ULPS u X as if all had one sign:

    tol_x = (XPBD_ULPS N (N + 1) / 2 + 4) u X,   tol_v = (XPBD_ULPS N + 4) u X / dt + (V_ULPS N + 4) u V

(XPBD_ULPS = 2; about 3.5 standard deviations of the random sum at N = 16, 3 at N = 1: a
statistical bound, not a worst case, which would be 14 roundings a substep and no catch at 128^2).
The projections do not amplify an error: each moves p_i by a fraction w / (w_i + w_j + alpha_tilde)
<= 0.02 of its constraint's change. Measured (tests/test_cloth.py prints them), the same bits on
PoCL, llvmpipe and warp:cpu: positions at 0.09 to 0.34 of tol_x, velocities at 0.08 to 0.34 of tol_v
(3^2 to 32^2, one substep and a frame, sphere, soa, replay). Caught: alpha doubled at 14 x tol_x,
the last colour skipped at 21 x (17^2, a frame, every backend); at 128^2 a float32 NumPy twin of the
kernels put those at 1.8 x and 3 x, itself at 0.18.
"""

from __future__ import annotations

import math

import numpy as np

from gpgpu.workloads.axes import Axis
from gpgpu.workloads.cloth import geometry, model
from gpgpu.workloads.common import GROUP_SHAPES, group_axis
from gpgpu.workloads.spec import Cell, Check, Readout, Traffic, Variant, Work, Workload

U = 2.0**-24
X_ULPS = 2
V_ULPS = 4
OMEGA = 500.0  # 1/s: the springs' highest frequency, 490 /s (model.py), rounded up
XPBD_ULPS = 2  # xpbd: a substep's rounding of a position, in u X (one ulp, one standard deviation)

AXES = [
    Axis("dim", "int", (128,), minimum=3, maximum=2048,
         help="particles along each side of the square cloth (dim^2 particles; 3: the smallest with every "
              "spring kind)"),
    Axis("substeps", "int", (model.SUBSTEPS,), minimum=1, maximum=256,
         help="substeps of dt = 1/960 s the cell runs (16: one frame at 60 fps, the benchmark's unit)"),
    Axis("collider", "str", ("off",), choices=("off", "sphere"),
         help="off: the benchmark's cloth; sphere: a sphere under the cloth's middle, particles projected out"),
    Axis("local_size", "int", (128,), minimum=1, maximum=1024, role="launch",
         help="work-group size of the 1-D kernels (per spring, per particle)"),
    group_axis("32x4", GROUP_SHAPES),
    Axis("fusion", "str", ("fused",), choices=("fused", "split"), role="memory",
         help="fused: force and integrate in one launch per substep; split: a force pass writes the forces "
              "to global memory, an integrate pass reads them"),
    Axis("layout", "str", ("aos",), choices=("aos", "soa"), role="memory",
         help="aos: a float4 (x, y, z, w) per particle; soa: four rows of dim^2 floats (what a CPU vectorising "
              "across work-items wants)"),
    Axis("launch", "str", ("each",), choices=("each", "replay"), role="launch",
         help="each: every substep's kernels launched with their arguments; replay: recorded once, replayed "
              "(CUDA graph; OpenCL kernels with arguments set once; GL programs and buffers bound once a frame)"),
]

VARIANTS = [
    Variant("gather-csr", "per particle: its springs summed in a fixed order from a CSR adjacency "
            "(row offsets, then neighbour index and rest length per edge): deterministic, no atomics",
            ("local_size", "fusion", "layout", "launch"), traits=frozenset({"gather"})),
    Variant("stencil", "per particle on the structured grid: the 12 neighbours implicit in (x, y), "
            "bounds-checked, no index buffers; 2-D work-groups", ("group", "fusion", "layout", "launch"),
            traits=frozenset({"gather", "stencil"})),
    Variant("stencil-local", "stencil with the work-group's positions and velocities and a 2-wide halo "
            "staged in local/shared memory first", ("group", "fusion", "layout", "launch"),
            traits=frozenset({"gather", "stencil", "local"})),
    Variant("scatter-atomic", "per spring: its force added to both ends with float atomics (Warp's "
            "benchmark_cloth_warp kernel: wp.atomic_add; OpenCL compare-and-swap on the float's bits, "
            "cl_ext_float_atomics or NVIDIA's red.global.add.f32; GLSL GL_NV/EXT_shader_atomic_float), then an "
            "integrate pass that also clears the forces; order-dependent sums, never bit-reproducible",
            ("local_size", "layout", "launch"), traits=frozenset({"atomic"})),
    Variant("xpbd", "XPBD (Macklin et al. 2016): every spring a distance constraint of compliance 1/k_e, "
            "one Gauss-Seidel iteration a substep over 16 colours of springs (no two of a colour share a "
            "particle; one launch each, per spring, in a fixed order), between a predict and a velocity "
            "launch; undamped. No fusion axis: each colour must see the whole previous colour's positions, "
            "so the colours are launches of their own",
            ("local_size", "layout", "launch"), traits=frozenset({"xpbd"})),
    Variant("library", "benchmark_cloth_numpy's formulation in float32 NumPy: the spring list evaluated "
            "vectorised, np.add.at scattering the forces, then the Euler step (and the collider's "
            "projection), per frame returning the positions", baseline=True),
    Variant("warp-example", "the installed warp package's examples/benchmarks/benchmark_cloth_<api>.py "
            "integrator of this backend itself, loaded by path, on this cloth (no collider): NumPy's "
            "NpIntegrator, Warp's WpIntegrator (its g is -9.81: checked against a reference at that g), "
            "CuPy's CpIntegrator, jax's JxIntegrator; its end-to-end time is the script's simulate(), "
            "read-back included", baseline=True),
]


class Cloth(Workload):
    def make_inputs(self, params: dict, rng: np.random.Generator) -> dict[str, np.ndarray]:
        """The fixed starting state (no draw: the rng is not used). Tests may add `gravity`."""
        x, v = model.initial_state(params["dim"], params["collider"] == "sphere")
        return {"x": x, "v": v}

    def reference(self, params: dict, inputs: dict) -> dict:
        dim = params["dim"]
        collider = model.sphere(dim) if params["collider"] == "sphere" else None
        x, v = model.advance64(inputs["x"], inputs["v"], dim, params["substeps"], collider, gravity_of(inputs))
        return {"x": x, "v": v}

    def check(self, cell: Cell, inputs: dict, reference: dict, outputs: dict,
              context: dict | None = None) -> Check:
        xpbd = self.variant(cell.variant).has("xpbd")
        if xpbd:
            reference = xpbd_reference(cell.p, inputs, reference)
        elif "gravity" in outputs:  # a baseline with its own g built in (benchmark_cloth_warp.py: -9.81)
            reference = gravity_reference(cell.p, inputs, reference, float(outputs["gravity"]))
        return check_state(cell.p["dim"], cell.p["substeps"], inputs, reference, outputs,
                           self.variant(cell.variant).tolerance, xpbd)

    def traffic(self, cell: Cell) -> Traffic:
        """Compulsory: each substep reads and writes every particle's position and velocity
        (xyz, float32: 24 bytes each way); flops as geometry.FLOPS_PER_SPRING per spring and
        FLOPS_PER_PARTICLE per particle, each substep (xpbd: FLOPS_PER_CONSTRAINT and
        FLOPS_PER_XPBD_PARTICLE)."""
        dim, steps = cell.p["dim"], cell.p["substeps"]
        n, m = dim * dim, model.spring_count(dim)
        if self.variant(cell.variant).has("xpbd"):  # its own arithmetic: a constraint a spring
            flops = steps * (geometry.FLOPS_PER_CONSTRAINT * m + geometry.FLOPS_PER_XPBD_PARTICLE * n)
        else:
            flops = steps * (geometry.FLOPS_PER_SPRING * m + geometry.FLOPS_PER_PARTICLE * n)
        return Traffic(bytes_read=24 * n * steps, bytes_written=24 * n * steps, flops=flops, kind="copy")

    def work(self, cell: Cell) -> Work:
        """Particles advanced, summed over the cell's substeps (frames/s = this / dim^2 / 16)."""
        return Work(cell.p["dim"] ** 2 * cell.p["substeps"], "particle-substeps")


def gravity_of(inputs: dict) -> float:
    """The model's g, unless the inputs carry another (the tests' force-balance case: 0)."""
    return float(inputs.get("gravity", model.GRAVITY))


def gravity_reference(params: dict, inputs: dict, reference: dict, gravity: float) -> dict:
    """The float64 reference of the cell's inputs under another g, computed once and kept in the
    reference dict (as xpbd_reference does); the cell's own where g is the inputs'."""
    if gravity == gravity_of(inputs):
        return reference
    key = ("gravity", gravity, params["substeps"])
    if key not in reference:
        x, v = model.advance64(inputs["x"], inputs["v"], params["dim"], params["substeps"], None, gravity)
        reference[key] = {"x": x, "v": v}
    return reference[key]


def xpbd_reference(params: dict, inputs: dict, reference: dict) -> dict:
    """The float64 XPBD reference of the cell's inputs. The harness computes one reference per input
    state (shared by every variant), the explicit one: the XPBD one is computed here the first time
    an xpbd cell is checked and kept in that reference dict for the next."""
    key = ("xpbd", params["substeps"])
    if key not in reference:
        collider = model.sphere(params["dim"]) if params["collider"] == "sphere" else None
        x, v = model.xpbd_advance64(inputs["x"], inputs["v"], params["dim"], params["substeps"], collider,
                                    gravity_of(inputs))
        reference[key] = {"x": x, "v": v}
    return reference[key]


def tolerances(dim: int, substeps: int, reference: dict, xpbd: bool = False) -> tuple[float, float]:
    """(tol_x, tol_v) of the module docstring (the explicit integrator's, or xpbd's)."""
    scale_x = max(float(np.abs(reference["x"]).max()), model.side(dim))
    scale_v = max(float(np.abs(reference["v"]).max()), abs(model.GRAVITY) * model.DT)
    if xpbd:
        tol_x = (XPBD_ULPS * substeps * (substeps + 1) / 2 + 4) * U * scale_x
        return tol_x, (XPBD_ULPS * substeps + 4) * U * scale_x / model.DT + (V_ULPS * substeps + 4) * U * scale_v
    tol_x = (X_ULPS * substeps + 4) * U * scale_x
    return tol_x, OMEGA * tol_x + (V_ULPS * substeps + 4) * U * scale_v


def check_state(dim: int, substeps: int, inputs: dict, reference: dict, outputs: dict, floor: float = 0.0,
                xpbd: bool = False) -> Check:
    n = dim * dim
    x = np.asarray(outputs["x"], np.float32).reshape(-1, 4)
    v = np.asarray(outputs["v"], np.float32).reshape(-1, 4)
    if x.shape[0] != n or v.shape[0] != n:
        return Check(False, math.inf, math.inf, 0.0, f"{x.shape[0]} positions and {v.shape[0]} velocities, want {n}")
    bad = ~(np.isfinite(x).all(1) & np.isfinite(v).all(1))
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        return Check(False, math.inf, math.inf, 0.0,
                     f"{int(bad.sum())} particles not finite, first {i}: x {x[i]}, v {v[i]}")
    x0, v0 = inputs["x"], inputs["v"]
    if not np.array_equal(x[:, 3].view(np.uint32), x0[:, 3].view(np.uint32)):
        i = int(np.flatnonzero(x[:, 3].view(np.uint32) != x0[:, 3].view(np.uint32))[0])
        return Check(False, math.inf, math.inf, 0.0,
                     f"inverse mass (x.w) of particle {i} changed: {x0[i, 3]} -> {x[i, 3]}")
    pins = np.flatnonzero(x0[:, 3] == 0)
    moved = ~((x[pins, :3].view(np.uint32) == x0[pins, :3].view(np.uint32)).all(1)
              & (v[pins, :3].view(np.uint32) == v0[pins, :3].view(np.uint32)).all(1))
    if moved.any():
        i = int(pins[np.flatnonzero(moved)[0]])
        return Check(False, math.inf, math.inf, 0.0, f"pinned particle {i} changed: x {x0[i, :3]} -> {x[i, :3]}, "
                     f"v {v0[i, :3]} -> {v[i, :3]} (must be bit-exact)")
    tol_x, tol_v = tolerances(dim, substeps, reference, xpbd)
    scale = max(float(np.abs(reference["x"]).max()), model.side(dim))
    tol_x, tol_v = max(tol_x, floor * scale), max(tol_v, floor * scale)
    ex = np.abs(x[:, :3].astype(np.float64) - reference["x"]).max(1)
    ev = np.abs(v[:, :3].astype(np.float64) - reference["v"]).max(1)
    wx, wv = int(np.argmax(ex)), int(np.argmax(ev))
    ok = bool(ex[wx] <= tol_x and ev[wv] <= tol_v)
    detail = (f"{substeps} substeps; positions: worst {ex[wx]:.3g} at particle {wx} against {tol_x:.3g} "
              f"({ex[wx] / tol_x:.2f} of it); velocities: worst {ev[wv]:.3g} at {wv} against {tol_v:.3g} "
              f"({ev[wv] / tol_v:.2f}); pinned bit-exact")
    if not ok:
        detail += f"; {int((ex > tol_x).sum())} positions and {int((ev > tol_v).sum())} velocities out of bound"
    return Check(ok, float(ex[wx]), float(ex[wx]) / scale, tol_x, detail)


WORKLOAD = Cloth(
    "cloth",
    "mass-spring cloth (Warp's benchmark_cloth): one frame of 16 substeps of a dim x dim grid",
    AXES,
    problem_axes=("dim", "substeps", "collider"),
    variants=VARIANTS,
    input_axes=("dim", "collider"),
    reference_axes=("substeps",),  # the reference advances the inputs by the cell's substeps
    readout=Readout(pivots=("layout", "fusion", "launch"), table_pivot="layout", contrast="layout"),
    order=60,
)
