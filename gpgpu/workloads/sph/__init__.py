"""`sph`: one step of smoothed-particle hydrodynamics after Müller, Charypar, Gross 2003 (SCA):
density by poly6 (the particle's own term included), pressure from Müller's equation of state
p = k (rho - rho0), the pressure force by the spiky kernel's gradient, viscosity by the viscosity
kernel's Laplacian, gravity, a box; semi-implicit Euler. The formulas, constants and sign
convention are in gpgpu/workloads/sph/model.py (which holds them in code; every constant is rounded
to float32 once and the reference computes in float64 from those values).

Scenes (axis `scene`):
- dam-break: Kelager's (2006) published "water" set: h = 0.0457 m, m = 0.02 kg, rho0 = 998.29,
  k = 3, mu = 3.5, g = -9.82; dt = 0.0025 s (a quarter of his 0.01 s); walls multiply the normal
  velocity by -0.5. A column a wide, 2a tall, a deep at the corner of a box 4a x 3a x a, on a
  cubic lattice whose spacing puts an interior particle at rho0 (0.02685 m: 19 neighbours).
  Müller's pressure sign.
- warp-example: NVIDIA Warp's examples/core/example_sph.py set, so the two can be compared on the
  same work: h = 0.8, m = 0.01 h^3, rho0 = 1, k = 20, mu = 0.025, dt = 0.008, g = -0.1, damping
  -0.95, a 25 x 100 x 25 lattice of spacing h in an 80^3 box at its 62,500 particles (nr x 4nr x
  nr, box 4 nr h, at other n). Warp's pressure sign (-1 x Müller's: its lattice density 0.0157 is
  far below rho0, every pressure negative, the net force repulsive). Differences from Warp's own
  step, stated: the box is applied after the drift (Warp clamps before the kick), it has a ceiling
  (never reached), and the initial jitter comes from NumPy (0.001 h Gaussian, seeded), not
  wp.rand.
Initial state: the lattice with 0.001 h Gaussian jitter and velocities uniform in +-0.01 sqrt(|g| h)
per axis (so viscosity acts); one cell of the benchmark = one step from it: a density pass, then a
force + integrate pass, both gathers (each particle writes its own result: deterministic).

Variants (the neighbour search):
- brute-force: every particle against every other (tiles in local memory): the oracle.
- grid-counting: the uniform grid by a stable counting sort (the shared build,
  gpgpu/workloads/shared), then gathers over the (2R + 1)^3 cells around a particle's own.
  Axis cell_order: the cells' linear id is row-major, (z G_y + y) G_x + x (the gathers read
  (2R + 1)^2 rows of 2R + 1 cells, each row one contiguous run of the sorted order), or Morton
  (x, y and z bits interleaved over a cube of 2^b cells a side, b the bits of the longest axis:
  neighbouring cells mostly near in memory; the gathers read each cell's run on its own). Both
  visit cells in the same (z, y, x) order and a cell's particles by index: the sums are the same.
  Axis reorder=yes copies the state into cell order first (the sorted order of the cell ids),
  reorder=no reads it in its own order through the sorted indices.
- grid-radix: the uniform grid by a radix sort of (cell id, index) pairs instead, then the
  same gathers (reorder and cell_order too), cell_start by a binary search per cell. OpenCL C and
  GLSL: an LSD sort of our own (4-bit digits, one pass per digit of the largest cell id: per-chunk
  digit counts, the shared scan, a stable in-order scatter per chunk). Warp:
  wp.utils.radix_sort_pairs over the id's bits (CUB's radix sort on CUDA, Warp's own on the CPU).
- atomic-buckets: fixed-capacity cell lists filled by atomic slots; an overflow fails the check by
  name ("bucket overflow"); the slot order is the atomics': not bit-deterministic.
- library: NumPy float32 brute force (all pairs by chunks of rows, then the pair terms summed by
  bincount): the competitor of the PoCL bar.
- warp-example (warp backend only): one substep of Warp's unmodified example_sph (its kernels and
  HashGrid, loaded from the installed package by path; Example.__init__ for its constants and
  grid) at the warp-example scene: the GPU bar's side-by-side baseline. Example itself computes
  n = int(80 * 20 * 20 / 0.8^3) = 62,499 (the float quotient falls just below 62,500); the cell
  runs its own initialize_particles at the cell's n (<= 62,500, its 25 x 100 x 25 lattice). Its
  state is its own (its jitter, bounds before the kick): the check asks it to stay finite;
  tests/test_sph.py compares its densities and accelerations with our reference of this scene.
Grid variants: axis cell_size = h (27 cells searched) or h/2 (125 cells; fewer candidates outside h).

Check: per particle rho, x' and v' within the bounds model.bounds states (relative error
u (k + 16) for rho, with u = 2^-24 and k the neighbours; the accelerations' from the magnitude of
every pair term and the pressures' sensitivity to rho, times the distances' rounding u |x| / h);
a particle within its bound of a wall may take either branch. Overflow fails by name.

Traffic: compulsory = read x, v (float4 each) and write x', v' (float4: x' carries rho in w),
judged against the copy ceiling; work = particle-steps.
"""

from __future__ import annotations

import math

import numpy as np

from gpgpu.workloads.axes import Axis
from gpgpu.workloads.spec import Cell, Check, Readout, Traffic, Variant, Work, Workload
from gpgpu.workloads.sph import model as sph_model

AXES = [
    Axis("n", "count", (2**14,), minimum=1, maximum=2**22, help="particles (any n >= 1)"),
    Axis("scene", "str", ("dam-break",), choices=sph_model.SCENES, role="data",
         help="dam-break: Kelager's water set; warp-example: Warp example_sph's set"),
    Axis("local_size", "int", (64,), minimum=1, maximum=1024, role="launch", help="work-group size"),
    Axis("cell_size", "str", ("h",), choices=("h", "h/2"), role="memory",
         help="grid cell size: h (27 cells searched) or h/2 (125 cells)"),
    Axis("reorder", "str", ("yes",), choices=("yes", "no"), role="memory",
         help="grid variants: copy the state into cell order before the gathers"),
    Axis("cell_order", "str", ("row-major",), choices=sph_model.CELL_ORDERS, role="memory",
         help="grid variants: the cells' linear order (row-major, or morton: x, y, z bits interleaved)"),
    Axis("capacity", "int", (32,), minimum=1, maximum=1024, role="memory",
         help="atomic-buckets: particles a cell's bucket holds (more overflow and fail the check)"),
]

VARIANTS = [
    Variant("grid-counting", "uniform grid by a stable counting sort (shared build), gathers over the "
            "searched cells as contiguous rows; reorder=yes reads the state in cell order",
            ("local_size", "cell_size", "reorder", "cell_order"), traits=frozenset({"grid", "sorted"})),
    Variant("grid-radix", "uniform grid by an LSD radix sort of (cell id, index) pairs (stable), then the "
            "grid-counting gathers", ("local_size", "cell_size", "reorder", "cell_order"),
            traits=frozenset({"grid", "sorted"})),
    Variant("atomic-buckets", "fixed-capacity cell buckets filled by atomic slots (overflow detected), "
            "gathers over the searched cells' slots; slot order varies run to run",
            ("local_size", "cell_size", "capacity"), traits=frozenset({"grid", "atomic"})),
    Variant("brute-force", "every particle against every other (tiles in local memory): O(N^2), the "
            "oracle of the neighbour search", ("local_size",), traits=frozenset({"local"})),
    Variant("library", "NumPy float32 brute force: all pairs by chunks of rows, pair terms summed by "
            "bincount", baseline=True),
    Variant("warp-example", "one substep of Warp's unmodified examples/core/example_sph.py (HashGrid), "
            "the side-by-side baseline at its own parameters", baseline=True),
]

STATE_BYTES = 32  # float4 position and float4 velocity


class SPH(Workload):
    def make_inputs(self, params: dict, rng: np.random.Generator) -> dict[str, np.ndarray]:
        x, v = sph_model.initial_state(sph_model.model_for(params), rng)
        return {"x": x, "v": v}

    def reference(self, params: dict, inputs: dict) -> dict:
        # the physics only: the grid's cell size and order are how a kernel searches, not what it computes
        physics = sph_model.model_for({"n": params["n"], "scene": params["scene"]})
        return sph_model.reference_step(inputs["x"], inputs["v"], physics)

    def check(self, cell: Cell, inputs: dict, reference: dict, outputs: dict,
              context: dict | None = None) -> Check:
        p = cell.p
        n = int(p["n"])
        overflow = int(np.asarray(outputs.get("overflow", 0)).reshape(-1)[0])
        if overflow:
            return Check(False, math.inf, math.inf, 0.0,
                         f"bucket overflow: {overflow} particles did not fit capacity {p.get('capacity')}")
        if outputs.get("own_state"):  # warp-example: Warp's own step from its own state
            x = np.asarray(outputs["x"])
            ok = bool(np.isfinite(x).all() and x.shape == (n, 3))
            return Check(ok, 0.0, 0.0, 0.0, "" if ok else "Warp's example_sph step gave non-finite positions")
        got = {k: np.asarray(outputs[k]) for k in ("x", "v", "rho")}
        if got["x"].shape != (n, 3) or got["v"].shape != (n, 3) or got["rho"].shape != (n,):
            return Check(False, math.inf, math.inf, 0.0, f"outputs of shape {got['x'].shape} / {got['v'].shape} / "
                         f"{got['rho'].shape}, want ({n}, 3) / ({n},)")
        r = sph_model.compare(inputs["x"], inputs["v"], got, reference, sph_model.model_for(p))
        return Check(r.ok, r.max_abs_err, r.rel_err, r.tolerance, r.detail)

    def traffic(self, cell: Cell) -> Traffic:
        n = int(cell.p["n"])
        return Traffic(bytes_read=STATE_BYTES * n, bytes_written=STATE_BYTES * n, kind="copy")

    def work(self, cell: Cell) -> Work:
        return Work(int(cell.p["n"]), "particle-steps")


WORKLOAD = SPH(
    "sph",
    "one SPH step (Müller 2003: poly6 density, spiky pressure, viscosity, gravity, box) of N particles",
    AXES,
    problem_axes=("n", "scene"),
    variants=VARIANTS,
    input_axes=("n", "scene"),
    readout=Readout(pivots=("cell_size",), table_pivot="cell_size", contrast="cell_size", headline="work"),
    order=45,
)
