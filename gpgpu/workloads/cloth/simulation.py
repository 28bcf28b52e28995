"""A running cloth on a kernel backend's device: what `gpgpu simulate cloth` draws.

    sim = simulation(device, "stencil", {"dim": 64}, seed=1)
    for frame in range(frames):
        sim.step()                      # one frame: 16 substeps on the device
        draw(sim.positions(), sim.triangles(), sim.bounds)

`device` is an opened device of a kernel backend (what the harness passes to setup); `params` the
cell's axis values (any the spec declares; the rest take its defaults); `seed` is unused (the
cloth's starting state is fixed: the benchmark's state, model.initial_state). Each step is the
benchmark's frame itself, the cell's launches from its initial buffers, after which the state it
ends in is copied into those buffers (`carry`), so the next frame goes on from it."""

from __future__ import annotations

from typing import Any

import numpy as np

from gpgpu.errors import BadInput, GpgpuError, Skip
from gpgpu.workloads.cloth import WORKLOAD, model
from gpgpu.workloads.spec import Cell

FRAME_MARGIN = 0.1  # of the cloth's side, around the box the cloth can swing through


class Simulation:
    """name: the cell it runs, as the harness prints it; bounds: (lo, hi) float32 (3,) each, the box
    the cloth can reach hanging from its pins (a side S wide, down to about -1.2 S, swinging to
    z = -S past its pins); radius: half the spacing; triangles(): two per grid square."""

    def __init__(self, cell: Cell, device: Any, launch, carry, initial: tuple[np.ndarray, np.ndarray]):
        self.cell, self.device, self._launch, self._carry = cell, device, launch, carry
        self._initial = initial
        self.name = cell.label(WORKLOAD.axes)
        self.dim = cell.p["dim"]
        self.frames = 0
        s = max(model.side(self.dim), model.SPACING)
        m = FRAME_MARGIN * s
        self.bounds = (np.array([-m, -1.2 * s - m, -s - m], np.float32), np.array([s + m, m, s + m], np.float32))
        self.radius = 0.5 * model.SPACING

    def step(self) -> None:
        """One frame (the cell's substeps), enqueued; the next one goes on from where it ends."""
        self._launch.run()
        self._carry()
        self.frames += 1

    def state(self) -> tuple[np.ndarray, np.ndarray]:
        """The current (n, 4) float32 positions (inverse mass in w) and velocities."""
        if not self.frames:
            return self._initial
        self.device.synchronize()
        out = self._launch.outputs()
        return out["x"], out["v"]

    def positions(self) -> np.ndarray:
        return np.ascontiguousarray(self.state()[0][:, :3])

    def triangles(self) -> np.ndarray:
        return model.triangles(self.dim)

    def close(self) -> None:
        if self._launch is not None:
            self.device.synchronize()
            self._launch = self._carry = None


def simulation(device, variant: str, params: dict, seed: int) -> Simulation:
    backend = device.info.backend
    spec = WORKLOAD.variant(variant)
    if spec.baseline:
        raise BadInput("cloth simulation variant (a kernel)", variant,
                       [v.name for v in WORKLOAD.variants.values() if not v.baseline])
    full = {a: WORKLOAD.axes[a].default[0] for a in WORKLOAD.variant_axes(variant)}
    full.update({k: v for k, v in params.items() if k in full})
    cell = Cell(WORKLOAD.name, variant, device.info.slug, tuple(full.items()))
    impl = WORKLOAD.implementations(backend)
    if impl is None or not hasattr(impl, "prepare"):
        raise GpgpuError(f"cloth has no {backend} implementation to simulate with")
    if variant in getattr(impl, "UNSUPPORTED", {}):
        raise Skip(impl.UNSUPPORTED[variant])
    inputs = WORKLOAD.make_inputs(full, np.random.default_rng(seed))
    launch, carry = impl.prepare(cell, device, inputs)
    return Simulation(cell, device, launch, carry, (inputs["x"], inputs["v"]))
