"""cloth baselines on the host, both on benchmark_cloth's schedule (a frame of substeps, the
positions handed back on the host each frame):

library:      benchmark_cloth_numpy.py's formulation, written here: float32 arrays, the benchmark's
              spring list gathered and evaluated vectorised, np.add.at scattering -f_s and +f_s to
              the two ends, the semi-implicit Euler step (float64 gravity row, as there), forces
              cleared; plus this suite's sphere collider in NumPy when the cell has one.
warp-example: the installed warp package's examples/benchmarks/benchmark_cloth_numpy.py NpIntegrator
              itself, loaded from its file (nothing of it is copied), handed this cloth's arrays: the
              evidence that `library` is that benchmark (their times agree). Its g is -9.8, as here.

On the host the benchmark's per-frame position read-back is the positions array itself (NumPy
returns it without a copy), so end_to_end is the frame. Each timed frame starts from the cell's
state: `reset` (untimed) copies it back into the arrays the frame updates in place.
"""

from __future__ import annotations

import types
from pathlib import Path

import numpy as np

from gpgpu.errors import Skip
from gpgpu.workloads.cloth import model
from gpgpu.workloads.cloth.geometry import bits
from gpgpu.workloads.shared import warp_examples
from gpgpu.workloads.spec import Cell, Launch

EXAMPLE = "examples/benchmarks/benchmark_cloth_numpy.py"


def spring_arrays(dim: int) -> dict[str, np.ndarray]:
    """The benchmark's per-spring arrays (benchmark_cloth.Cloth): indices flat (2m,) int32,
    rest lengths, stiffness and damping (m,) float32."""
    pairs, kinds = model.springs(dim)
    m = len(pairs)
    return {"spring_indices": pairs.reshape(-1).astype(np.int32), "spring_lengths": model.rest_lengths(kinds),
            "spring_stiffness": np.full(m, model.KE, np.float32), "spring_damping": np.full(m, model.KD, np.float32)}


def eval_springs(x, v, indices, rest, ke, kd, f) -> None:
    """benchmark_cloth_numpy.eval_springs, in these words: the springs' forces into f."""
    i, j = indices[:, 0], indices[:, 1]
    xij = x[i] - x[j]
    vij = v[i] - v[j]
    length = np.linalg.norm(xij, axis=1)
    direction = (xij.T * (1.0 / length)).T
    c = length - rest
    dcdt = np.sum(direction * vij, axis=1)
    fs = direction.T * (ke * c + kd * dcdt)
    np.add.at(f, i, -fs.T)
    np.add.at(f, j, fs.T)


def integrate(x, v, f, w, dt, gravity: float) -> None:
    """benchmark_cloth_numpy.integrate_particles: v += (f w + g) dt, x += v dt, f cleared; a
    particle with w = 0 gets no gravity (and, at rest, stays put)."""
    g = np.array((0.0, gravity, 0.0))
    a_ext = g * (w > 0.0)[:, None]
    v += ((f.T * w).T + a_ext) * dt
    x += v * dt
    f *= 0.0


def collide(x, v, w, centre: np.ndarray, radius: np.float32) -> None:
    """The sphere collider (model.py) in float32 NumPy: moving particles inside projected out, the
    inward part of their velocity removed."""
    p = x - centre
    dist = np.sqrt(np.sum(p * p, axis=1))
    inside = (dist < radius) & (dist > 0) & (w > 0)
    if inside.any():
        normal = p[inside] / dist[inside][:, None]
        x[inside] = centre + radius * normal
        vn = np.minimum(np.sum(v[inside] * normal, axis=1), np.float32(0))
        v[inside] -= vn[:, None] * normal


def setup_library(cell: Cell, device, inputs: dict) -> Launch:
    p = cell.p
    dim, substeps = p["dim"], p["substeps"]
    gravity = float(inputs.get("gravity", model.GRAVITY))
    x0, v0 = inputs["x"], inputs["v"]
    arrays = spring_arrays(dim)
    indices = arrays["spring_indices"].reshape(-1, 2)
    rest, ke, kd = arrays["spring_lengths"], arrays["spring_stiffness"], arrays["spring_damping"]
    positions = np.ascontiguousarray(x0[:, :3])
    velocities = np.ascontiguousarray(v0[:, :3])
    w = np.ascontiguousarray(x0[:, 3])
    forces = np.zeros_like(positions)
    centre, radius = model.sphere(dim)
    collider = p["collider"] == "sphere"
    dt = model.DT

    def reset() -> None:
        positions[:] = x0[:, :3]
        velocities[:] = v0[:, :3]
        forces[:] = 0.0

    def simulate() -> np.ndarray:
        for _ in range(substeps):
            eval_springs(positions, velocities, indices, rest, ke, kd, forces)
            integrate(positions, velocities, forces, w, dt, gravity)
            if collider:
                collide(positions, velocities, w, centre, np.float32(radius))
        return positions

    return Launch(run=simulate, outputs=lambda: state(positions, velocities, x0, v0), reset=reset,
                  end_to_end=simulate,
                  launch_shape={"call": "benchmark_cloth_numpy's eval_springs (np.add.at) + integrate_particles"
                                + (" + sphere projection" if collider else ""), "springs": len(rest),
                                "gravity": bits(gravity)})


def state(positions, velocities, x0, v0) -> dict[str, np.ndarray]:
    x, v = x0.copy(), v0.copy()
    x[:, :3], v[:, :3] = positions, velocities
    return {"x": x, "v": v}


def example_module() -> types.ModuleType:
    """warp's examples/benchmarks/benchmark_cloth_numpy.py (it imports NumPy only)."""
    return warp_examples.load(EXAMPLE)


def require_benchmark_cell(p: dict, inputs: dict, script: str) -> None:
    """Skip a cell that warp's benchmark_cloth scripts cannot run: they have no collider, and each
    has its own g built in (-9.8, or -9.81 in benchmark_cloth_warp.py: its check then uses a
    reference at that g), so inputs carrying another g (the tests' force balance at 0) are out."""
    if p["collider"] != "off":
        raise Skip(f"warp's {Path(script).name} has no collider")
    if "gravity" in inputs and float(inputs["gravity"]) != model.GRAVITY:
        raise Skip(f"warp's {Path(script).name} has its own g built in, not {float(inputs['gravity'])}")


def example_cloth(dim: int, x0: np.ndarray, v0: np.ndarray) -> types.SimpleNamespace:
    """What NpIntegrator reads of benchmark_cloth.Cloth (which itself imports pxr): this cloth's
    state and spring arrays under the benchmark's attribute names."""
    arrays = spring_arrays(dim)
    return types.SimpleNamespace(positions=np.ascontiguousarray(x0[:, :3]), velocities=np.ascontiguousarray(v0[:, :3]),
                                 inv_masses=np.ascontiguousarray(x0[:, 3]), num_particles=dim * dim,
                                 num_springs=len(arrays["spring_lengths"]), **arrays)


def setup_example(cell: Cell, device, inputs: dict) -> Launch:
    p = cell.p
    require_benchmark_cell(p, inputs, EXAMPLE)
    module = example_module()
    x0, v0 = inputs["x"], inputs["v"]
    cloth = example_cloth(p["dim"], x0, v0)
    integrator = module.NpIntegrator(cloth)
    substeps = p["substeps"]
    frame_dt = substeps * model.DT  # simulate() divides by the substeps: dt = 1/960 exactly again

    def reset() -> None:
        cloth.positions[:] = x0[:, :3]
        cloth.velocities[:] = v0[:, :3]
        integrator.forces[:] = 0.0

    def simulate() -> np.ndarray:
        return integrator.simulate(frame_dt, substeps)

    return Launch(run=simulate, outputs=lambda: state(cloth.positions, cloth.velocities, x0, v0), reset=reset,
                  end_to_end=simulate,
                  launch_shape={"call": f"{module.__file__}: NpIntegrator.simulate(dt, substeps)",
                                "springs": cloth.num_springs})


IMPLEMENTATIONS = {"library": setup_library, "warp-example": setup_example}
