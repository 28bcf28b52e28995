"""`particles`: one step of a particle system with gravity, wind drag, walls, a sphere collider and
particle-particle contact forces (DEM), after NVIDIA's CUDA sample `particles` (Simon Green 2010).

The model (gpgpu/workloads/particles/model.py holds it in code; every constant is rounded to
float32 once and the reference computes in float64 from those values):

- Box [-1, 1]^3, N particles of radius r = (1/64) cbrt(16384 / N) (the sample's r = 1/64 at
  N = 16384, its packing at every N), mass 1. Uniform grid of G = floor(1/r) cells per side
  (cell size 2/G >= 2r, so every contact lies within the 27 cells around a particle's own):
  cell = clamp(floor((x + 1) G / 2), 0, G - 1) per axis, linear id (z G + y) G + x.
- Initial state (seeded NumPy, the same for every backend): a jittered lattice filling a cube in
  the upper half of the box (top layer at y = 0.9, lower for large r), spacing 2.05 r along x and
  z and 1.95 r along y (the layers overlap by 0.05 r), jitter uniform +-0.05 r per axis, so real
  contacts exist (about 2.1 neighbours per particle, overlaps up to 0.15 r) and some pairs sit just
  apart; velocities uniform in +-0.002 per axis. Nothing starts near a wall or the collider.
- One cell of the benchmark = one step, semi-implicit Euler, every force from the step's input
  state (x, v), so every variant computes the same function:
      F_i = sum over j != i with |x_j - x_i| < 2r of
            -k_s delta n + (delta / 2r) (k_d v_rel + k_t v_t),
      d = x_j - x_i, n = d / |d|, delta = 2r - |d|, v_rel = v_j - v_i, v_t = v_rel - (v_rel . n) n;
      v' = v + dt (g + c_w (w - v) + F_i),  x' = x + dt v';
  then the walls (per axis, x' beyond +-(1 - r) is clamped and that velocity component multiplied
  by -e), then the sphere collider (centre c, radius R: where |x' - c| < R + r, x' is pushed to
  distance R + r along the normal and, if moving inward, the normal velocity reflected with
  restitution e: v' -= (1 + e)(v' . n) n). A pair at distance 0 has no normal and no force.
- Constants: dt = 0.5 (the sample's timestep); g = (0, -3e-4, 0) (the sample's gravity); k_s = 1,
  k_d = 0.04, k_t = 0.2 (the sample's spring 0.5, damping 0.02 and shear 0.1 are added to v with no
  dt: divided by dt here); c_w = 0.02 toward w = (0.004, 0, 0.002) (a wind the sample lacks;
  terminal fall speed |g| / c_w = 0.015); e = 0.5 (the sample's boundaryDamping -0.5); collider
  c = (0, -0.5, 0), R = 0.25, shrunk to 0.5 - 2r where that is smaller (N < 32: so neither the
  walls can push a particle into the sphere nor the sphere one out of the box), absent for N <= 4.
- Deliberate deviation from the sample: damping and shear scale with the overlap fraction
  delta / 2r, so the force is continuous at first touch (the sample's jumps from 0 to k_d |v_rel|,
  which would make a one-step comparison across summation orders, and float32 against float64
  contact decisions, ill-posed).

Variants (gather formulations write each particle's own result: bit-deterministic where their
neighbour order is fixed):
- sorted-grid: counting sort of the particles by cell (stable), then each particle gathers over
  the 27 cells, as 9 contiguous rows of 3 cells in sorted order; axis reorder=yes copies positions
  and velocities into sorted order first (the sample's reorderDataAndFindCellStart) so the
  neighbour reads are coherent. Bit-deterministic run to run (stable sort, fixed order).
- atomic-cells: per particle slot = atomic_inc(count[cell]); slot < capacity: cells[cell *
  capacity + slot] = i, else an overflow counter is incremented; collide walks the 27 cells'
  slots. An overflow is reported by the check ("cell-list overflow: K particles did not fit
  capacity C"), never passed for a result. The slot order is the atomics' order: not
  bit-deterministic (tested within the bound).
- brute-force: each work-item loops over all j (tiles staged in local memory in OpenCL and GLSL):
  the oracle of the neighbour search, O(N^2).
- library: the vectorised NumPy float32 step (grid by argsort, each unordered pair once over the
  half neighbourhood, forces summed by bincount): the competitor.
- warp-example (warp backend): one step of Warp's unmodified examples/core/example_dem.py on this
  cell's particles and radius (its HashGrid, built at 5 radii, its contact and integrate kernels,
  its constants): the GPU bar's side-by-side baseline. Its model is its own (cohesion, friction,
  ground plane), so its check asks for a finite state only.
Axis layout: aos (float4 position and velocity, w unused) or soa (x, y, z planes of n floats each).

Check (model.reference_step states and justifies it): per particle, max over components of
|x' - ref| and |v' - ref| within bound_v = 4 u (k_i + 8) dt A_i + 2u(|v'| + |v|), A_i = |g| +
c_w(|w| + |v_i|) + sum_j (k_s 2r + (k_d + 2 k_t)|v_rel|), u = 2^-24, k_i the neighbour count, and
bound_x = dt bound_v + 2u(|x'| + dt|v'|) + u (more where the collider pushes); a particle within
its bound of a wall or collider threshold may take either branch. Also: nothing NaN, every
particle inside the walls, none inside the collider, and for atomic-cells no overflow.

Traffic: compulsory = read x, v and write x', v' (24 bytes each way per particle), judged against
the copy ceiling; each variant states its own (neighbour reads, grid build) from the initial
lattice's density.
"""

from __future__ import annotations

import math

import numpy as np

from gpgpu.workloads.axes import Axis
from gpgpu.workloads.particles import model as particle_model
from gpgpu.workloads.spec import Cell, Check, Readout, Traffic, Variant, Work, Workload

AXES = [
    Axis("n", "count", (2**16,), minimum=1, maximum=2**22, help="particles (any n >= 1)"),
    Axis("layout", "str", ("aos",), choices=("aos", "soa"), role="memory",
         help="aos: float4 position and velocity; soa: x, y, z planes of n floats"),
    Axis("local_size", "int", (128,), minimum=1, maximum=1024, role="launch", help="work-group size"),
    Axis("capacity", "int", (16,), minimum=1, maximum=1024, role="memory",
         help="atomic-cells: particles a cell list holds (more overflow and fail the check)"),
    Axis("reorder", "str", ("yes",), choices=("yes", "no"), role="memory",
         help="sorted-grid: copy positions and velocities into sorted order before the gather"),
]

LAYOUT = ("layout", "local_size")
VARIANTS = [
    Variant("sorted-grid", "counting sort by cell (stable: deterministic), then a gather over the 27 "
            "neighbour cells as 9 contiguous rows; reorder=yes reads the state in sorted order",
            (*LAYOUT, "reorder"), traits=frozenset({"grid", "sorted"})),
    Variant("atomic-cells", "fixed-capacity cell lists filled by atomic slots (overflow detected and "
            "reported), then a gather over the 27 cells' slots; slot order varies run to run",
            (*LAYOUT, "capacity"), traits=frozenset({"grid", "atomic"})),
    Variant("brute-force", "every particle against every other (tiles in local memory): O(N^2), "
            "the oracle of the neighbour search", LAYOUT, traits=frozenset({"local"})),
    Variant("library", "vectorised NumPy float32: grid by argsort, each unordered pair once, forces "
            "summed with bincount", baseline=True),
    Variant("warp-example", "one step of Warp's unmodified examples/core/example_dem.py (HashGrid at 5 "
            "radii, its apply_forces and integrate) on this cell's particles and radius, its own "
            "constants: the side-by-side baseline (warp backend only)", baseline=True),
]

STATE_BYTES = 24  # position and velocity, three float32 each


class Particles(Workload):
    def make_inputs(self, params: dict, rng: np.random.Generator) -> dict[str, np.ndarray]:
        x, v = particle_model.initial_state(int(params["n"]), rng)
        return {"x": x, "v": v}

    def reference(self, params: dict, inputs: dict) -> dict:
        return particle_model.reference_step(inputs["x"], inputs["v"], particle_model.model_for(params))

    def check(self, cell: Cell, inputs: dict, reference: dict, outputs: dict,
              context: dict | None = None) -> Check:
        p = cell.p
        n = int(p["n"])
        overflow = int(np.asarray(outputs.get("overflow", 0)).reshape(-1)[0])
        if overflow:
            return Check(False, math.inf, math.inf, 0.0,
                         f"cell-list overflow: {overflow} particles did not fit capacity {p.get('capacity')}")
        got_x, got_v = np.asarray(outputs["x"]), np.asarray(outputs["v"])
        if outputs.get("own_state"):  # warp-example: Warp's example_dem model, not ours
            ok = got_x.shape == (n, 3) and bool(np.isfinite(got_x).all() and np.isfinite(got_v).all())
            return Check(ok, 0.0, 0.0, 0.0, "" if ok else "Warp's example_dem step gave non-finite or misshapen state")
        if got_x.shape != (n, 3) or got_v.shape != (n, 3):
            return Check(False, math.inf, math.inf, 0.0, f"outputs of shape {got_x.shape} / {got_v.shape}, "
                         f"want ({n}, 3)")
        result = particle_model.compare(got_x, got_v, reference, particle_model.model_for(p))
        return Check(result.ok, result.max_abs_err, result.rel_err, result.tolerance, result.detail)

    def traffic(self, cell: Cell) -> Traffic:
        """Compulsory: positions and velocities read once and written once."""
        n = int(cell.p["n"])
        return Traffic(bytes_read=STATE_BYTES * n, bytes_written=STATE_BYTES * n, kind="copy")

    def work(self, cell: Cell) -> Work:
        """Particles advanced per step (the CUDA sample's particle-steps/s)."""
        return Work(int(cell.p["n"]), "particle-steps")


WORKLOAD = Particles(
    "particles",
    "one DEM step of N particles (gravity, wind drag, walls, sphere collider, contact forces)",
    AXES,
    problem_axes=("n",),
    variants=VARIANTS,
    input_axes=("n",),
    readout=Readout(pivots=("layout",), table_pivot="layout", contrast="layout"),
    order=40,
)
