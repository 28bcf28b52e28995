"""A running n-body simulation on a kernel backend's device: what `gpgpu simulate` draws.

    sim = simulation(device, "tiled-unrolled", {"n": 16384}, seed=1)
    for frame in range(frames):
        sim.step()                      # one step on the device, buffers reused, pairs swapped
        draw(sim.positions(), sim.bounds, sim.radius)

`device` is an opened device of a kernel backend (what the harness passes to setup: an OpenCL,
GLSL or Warp device); `params` the cell's axis values (at least `n`; the variant's other axes take
the spec's defaults); `seed` draws the initial state the benchmark draws (the rotating shell of
gpgpu/workloads/nbody/__init__.py). Each step is the benchmark's kernel itself, reading one pair of
buffers and writing the other."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from gpgpu.errors import BadInput, GpgpuError, Skip
from gpgpu.workloads.nbody import DT, SHELL, WORKLOAD, kinetic_energy, potential_energy
from gpgpu.workloads.spec import Cell

FRAME_MARGIN = 1.25  # the frame holds the initial shell's outer radius and a quarter more


class Simulation:
    """One simulation: `step()` advances it on the device, `positions()` reads it back.

    name:   the cell it runs, as the harness prints it
    bounds: (lo, hi), float32 (3,) each: a fixed cube around the initial shell, for framing
    radius: a point's size in world units, a third of the mean spacing of the shell's bodies
    """

    def __init__(self, cell: Cell, device: Any, stepper: Any, inputs: dict[str, np.ndarray]):
        self.cell, self.device, self._stepper = cell, device, stepper
        self.name = cell.label(WORKLOAD.axes)
        self.n = cell.p["n"]
        self.dt = DT
        self.steps = 0
        self.masses = inputs["x"][:, 3].copy()
        self._current = 0  # the buffer pair holding the latest state
        extent = np.float32(FRAME_MARGIN * SHELL[1])
        self.bounds = (np.full(3, -extent, np.float32), np.full(3, extent, np.float32))
        shell_volume = 4.0 / 3.0 * math.pi * (SHELL[1] ** 3 - SHELL[0] ** 3)
        self.radius = (shell_volume / self.n) ** (1.0 / 3.0) / 3.0

    def step(self, count: int = 1) -> None:
        """Advance `count` steps (enqueued; a read synchronizes)."""
        for _ in range(count):
            self._stepper.step(self._current)
            self._current = 1 - self._current
            self.steps += 1

    def state(self) -> tuple[np.ndarray, np.ndarray]:
        """The current (n, 4) float32 positions (mass in w) and velocities."""
        self.device.synchronize()
        return self._stepper.read(self._current)

    def positions(self) -> np.ndarray:
        """(n, 3) float32 positions."""
        return np.ascontiguousarray(self.state()[0][:, :3])

    def velocities(self) -> np.ndarray:
        return np.ascontiguousarray(self.state()[1][:, :3])

    def energy(self) -> float:
        """Kinetic plus softened potential energy of the current state (float64, on the host,
        O(n^2): for checks at small n)."""
        x, v = self.state()
        return kinetic_energy(x, v) + potential_energy(x)

    def close(self) -> None:
        """Release the device buffers (before the device itself is closed)."""
        if self._stepper is not None:
            self.device.synchronize()
            self._stepper.close()
            self._stepper = None

    def momentum(self) -> np.ndarray:
        """Total momentum sum m v (float64, (3,))."""
        return self.masses.astype(np.float64) @ self.velocities().astype(np.float64)


def simulation(device: Any, variant: str, params: dict, seed: int) -> Simulation:
    """A simulation of nbody/`variant` on `device` from the initial state drawn with `seed`."""
    spec = WORKLOAD
    backend = device.info.backend
    if spec.variant(variant).baseline:
        raise GpgpuError(f"nbody/{variant} is a library baseline, not a kernel: simulate a kernel variant "
                         f"({', '.join(v for v in spec.variants if not spec.variants[v].baseline)})")
    unknown = sorted(set(params) - set(spec.axes))
    if unknown:
        raise BadInput("nbody axis", unknown[0], list(spec.axes))
    values = {a: spec.axes[a].parse(params[a]) if a in params else spec.axes[a].default[0]
              for a in spec.variant_axes(variant)}
    cell = Cell(spec.name, variant, device.info.slug, tuple(values.items()))
    impl = spec.implementations(backend)
    make = getattr(impl, "stepper", None) if impl is not None else None
    if make is None:
        raise GpgpuError(f"nbody has no {backend} kernels to simulate with")
    try:
        spec.setup_for(variant, backend)  # a variant the backend declares unexpressible says why
        inputs = spec.make_inputs(values, np.random.default_rng(seed))
        stepper = make(cell, device, inputs)
    except Skip as skip:
        raise GpgpuError(f"{cell.label(spec.axes)} cannot run: {skip.reason}") from None
    return Simulation(cell, device, stepper, inputs)
