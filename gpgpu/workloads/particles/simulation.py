"""The particle system as a running simulation (what `gpgpu simulate particles` steps and renders):
the benchmark's step, ping-ponging two (position, velocity) buffer pairs on the device.

    simulation(device, variant, params, seed) -> Simulation

`device` is an opened device of a kernel backend (opencl, glsl, warp); `params` the variant's axis
values (missing ones take the axis defaults: n, layout, local_size, capacity, reorder); `seed`
draws the initial state exactly as the benchmark does. The library variant steps on the host
with NumPy (the device only names where it was asked to run)."""

from __future__ import annotations


import numpy as np

from gpgpu.errors import Skip
from gpgpu.workloads.particles import WORKLOAD
from gpgpu.workloads.particles import model as particle_model
from gpgpu.workloads.particles.geometry import plan
from gpgpu.workloads.spec import Cell

KERNEL_BACKENDS = ("opencl", "glsl", "warp")
LOOP_MARGIN = 4  # GLSL: the grid walks may grow this much over the initial state's before llvmpipe's limit


class Simulation:
    def __init__(self, device, variant: str, params: dict, seed: int):
        WORKLOAD.variant(variant)
        self.params = WORKLOAD.params_for(variant, params)
        self.variant = variant
        n = int(self.params["n"])
        self.model = particle_model.Model(n)
        x, v = particle_model.initial_state(n, np.random.default_rng(seed))
        self.steps = 0
        self._host = WORKLOAD.variant(variant).baseline
        if self._host:
            from gpgpu.workloads.particles import numpy as host_step

            self._step = host_step.step
            self._state = (x, v)
            return
        backend = device.info.backend
        if backend not in KERNEL_BACKENDS:
            raise Skip(f"particles simulates on a kernel backend ({', '.join(KERNEL_BACKENDS)}), not {backend}")
        WORKLOAD.setup_for(variant, backend)  # a variant not written there: Skip with the reason
        impl = WORKLOAD.implementations(backend)
        cell = Cell(WORKLOAD.name, variant, device.info.slug, tuple(self.params.items()))
        pl = plan(cell, self.model)
        self.stepper = impl.make_stepper(device, pl, x, LOOP_MARGIN)
        self.device = device
        self._a = self.stepper.upload(x, v)
        self._b = self.stepper.state()

    @property
    def name(self) -> str:
        return f"particles/{self.variant}: {self.model.n} particles of radius {self.model.radius:.4g}"

    @property
    def radius(self) -> float:
        return float(self.model.radius)

    @property
    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        return np.full(3, -1.0, np.float32), np.full(3, 1.0, np.float32)

    def step(self) -> None:
        """One step on the device (enqueued only): the state moves to the other buffer pair."""
        if self._host:
            self._state = self._step(*self._state, self.model)
        else:
            self.stepper.enqueue(self._a, self._b)
            self._a, self._b = self._b, self._a
        self.steps += 1

    def state(self) -> dict[str, np.ndarray]:
        """Positions, velocities (n, 3) float32 and the cell-list overflow of the last step."""
        if self._host:
            return {"x": self._state[0].copy(), "v": self._state[1].copy(), "overflow": np.zeros(1, np.uint32)}
        self.device.synchronize()
        return self.stepper.read(self._a)

    def positions(self) -> np.ndarray:
        return self.state()["x"]

    def close(self) -> None:
        self.stepper = self._a = self._b = None
        self._state = None


def simulation(device, variant: str, params: dict, seed: int) -> Simulation:
    return Simulation(device, variant, params, seed)
