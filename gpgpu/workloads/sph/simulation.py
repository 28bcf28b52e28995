"""SPH as a running simulation (what `gpgpu simulate sph` steps and renders): the benchmark's step,
ping-ponging two (position, velocity) buffer pairs on the device.

    simulation(device, variant, params, seed) -> Simulation

`device` is an opened device of a kernel backend (opencl, glsl, warp); `params` the variant's axis
values (missing ones take the axis defaults: n, scene, local_size, cell, reorder, capacity); `seed`
draws the initial state exactly as the benchmark does. The library variant steps on the host with
NumPy (brute force: small n only). The warp-example variant is a benchmark baseline, not a
simulation of ours."""

from __future__ import annotations


import numpy as np

from gpgpu.errors import Skip
from gpgpu.workloads.spec import Cell
from gpgpu.workloads.sph import WORKLOAD
from gpgpu.workloads.sph import model as sph_model
from gpgpu.workloads.sph.geometry import plan

KERNEL_BACKENDS = ("opencl", "glsl", "warp")
LOOP_MARGIN = 8  # GLSL: the grid walks may grow this much over the initial state's before llvmpipe's limit


class Simulation:
    def __init__(self, device, variant: str, params: dict, seed: int, model: sph_model.Model | None = None):
        WORKLOAD.variant(variant)
        if variant == "warp-example":
            raise Skip("sph/warp-example is Warp's own example (a benchmark baseline): simulate a variant of ours")
        self.params = WORKLOAD.params_for(variant, params)
        self.variant = variant
        self.model = model or sph_model.model_for(self.params)
        x, v = sph_model.initial_state(self.model, np.random.default_rng(seed))
        self.steps = 0
        self._host = WORKLOAD.variant(variant).baseline
        if self._host:
            from gpgpu.workloads.sph import numpy as host_step

            self._state = (x, v, np.zeros(len(x), np.float32))
            self._step = host_step.step
            return
        backend = device.info.backend
        if backend not in KERNEL_BACKENDS:
            raise Skip(f"sph simulates on a kernel backend ({', '.join(KERNEL_BACKENDS)}), not {backend}")
        WORKLOAD.setup_for(variant, backend)  # a variant not written there: Skip with the reason
        impl = WORKLOAD.implementations(backend)
        cell = Cell(WORKLOAD.name, variant, device.info.slug, tuple(self.params.items()))
        self.stepper = impl.make_stepper(device, plan(cell, self.model), x, LOOP_MARGIN)
        self.device = device
        self._a = self.stepper.upload(x, v)
        self._b = self.stepper.state()

    @property
    def name(self) -> str:
        return f"sph/{self.variant}: {self.model.n} particles, {self.model.scene.name}, h {self.model.h:.4g}"

    @property
    def radius(self) -> float:
        return float(0.5 * self.model.layout.spacing)

    @property
    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        return np.array(self.model.lo, np.float32), np.array(self.model.hi, np.float32)

    @property
    def time(self) -> float:
        return self.steps * self.model.dt

    def step(self) -> None:
        """One step on the device (enqueued only): the state moves to the other buffer pair."""
        if self._host:
            self._state = self._step(self._state[0], self._state[1], self.model)
        else:
            self.stepper.enqueue(self._a, self._b)
            self._a, self._b = self._b, self._a
        self.steps += 1

    def state(self) -> dict[str, np.ndarray]:
        """Positions, velocities (n, 3), the densities of the last step (n,) and the overflow."""
        if self._host:
            x, v, rho = self._state
            return {"x": x.copy(), "v": v.copy(), "rho": rho.copy(), "overflow": np.zeros(1, np.uint32)}
        self.device.synchronize()
        return self.stepper.read(self._a)

    def positions(self) -> np.ndarray:
        return self.state()["x"]

    def close(self) -> None:
        self.stepper = self._a = self._b = None
        self._state = None


def simulation(device, variant: str, params: dict, seed: int) -> Simulation:
    return Simulation(device, variant, params, seed)
