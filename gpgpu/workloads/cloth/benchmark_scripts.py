"""cloth/warp-example on the device backends: the integrators of the installed warp package's
examples/benchmarks/benchmark_cloth_{warp,cupy,jax}.py themselves, handed this cloth's arrays
(benchmark_cloth's GPU peers; the NumPy one is in cloth/numpy.py).

Each script's simulate(dt, substeps) runs a frame and hands the positions back on the host: that
unmodified call is the cell's end-to-end time, the figure benchmark_cloth.py reports. The device
time (`run`) is the same frame without the read-back: the script's own kernels or functions,
launched in the order its simulate() launches them (tests check the two agree bit for bit where the
order is fixed). Every timed frame starts from the cell's state (`reset`, untimed).

Where a script has its own constants they are kept: benchmark_cloth_warp.py's integrate_particles
has g = -9.81 built in (the others -9.8), so its outputs say so and the check uses a reference at
that g. benchmark_cloth_jax.py does not run on a current jax (below): it is skipped, with why."""

from __future__ import annotations

import numpy as np

from gpgpu.errors import Skip
from gpgpu.workloads.cloth import model
from gpgpu.workloads.cloth.numpy import example_cloth, require_benchmark_cell, state
from gpgpu.workloads.shared import warp_examples
from gpgpu.workloads.spec import Cell, Launch

SCRIPTS = {api: f"examples/benchmarks/benchmark_cloth_{api}.py" for api in ("warp", "cupy", "jax")}
WARP_GRAVITY = -9.81  # benchmark_cloth_warp.integrate_particles: wp.vec3(0.0, 0.0 - 9.81, 0.0)


def frame(p: dict) -> tuple[float, int]:
    """simulate()'s (dt, substeps): the scripts divide dt by the substeps, so dt/substeps = 1/960."""
    return p["substeps"] * model.DT, p["substeps"]


def setup_warp(cell: Cell, device, inputs: dict) -> Launch:
    import warp as wp

    script = SCRIPTS["warp"]
    require_benchmark_cell(cell.p, inputs, script)
    mod = warp_examples.load(script)
    x0, v0 = inputs["x"], inputs["v"]
    cloth = example_cloth(cell.p["dim"], x0, v0)
    integrator = mod.WpIntegrator(cloth, device.dev)  # its velocities start at zero: ours are set below
    with wp.ScopedDevice(device.dev):
        start_x = wp.array(cloth.positions, dtype=wp.vec3)
        start_v = wp.array(cloth.velocities, dtype=wp.vec3)
    dt, substeps = frame(cell.p)
    it = integrator

    def reset() -> None:
        wp.copy(it.positions, start_x)
        wp.copy(it.velocities, start_v)
        it.forces.zero_()

    def run() -> None:  # WpIntegrator.simulate's launches, without its read-back
        for _ in range(substeps):
            wp.launch(mod.eval_springs, dim=cloth.num_springs,
                      inputs=[it.positions, it.velocities, it.spring_indices, it.spring_lengths,
                              it.spring_stiffness, it.spring_damping, it.forces], device=it.device)
            wp.launch(mod.integrate_particles, dim=cloth.num_particles,
                      inputs=[it.positions, it.velocities, it.forces, it.invmass, dt / substeps], device=it.device)

    def outputs() -> dict:
        return {**state(it.positions.numpy(), it.velocities.numpy(), x0, v0), "gravity": WARP_GRAVITY}

    reset()
    run()  # loads the script's module, untimed
    device.synchronize()
    return Launch(run=run, outputs=outputs, reset=reset, end_to_end=lambda: it.simulate(dt, substeps),
                  launch_shape={"call": f"warp {script}: WpIntegrator (eval_springs with wp.atomic_add, "
                                        "integrate_particles)", "springs": cloth.num_springs, "gravity": WARP_GRAVITY})


def setup_cupy(cell: Cell, device, inputs: dict) -> Launch:
    cp = device.cupy
    script = SCRIPTS["cupy"]
    require_benchmark_cell(cell.p, inputs, script)
    mod = warp_examples.load(script)
    x0, v0 = inputs["x"], inputs["v"]
    cloth = example_cloth(cell.p["dim"], x0, v0)
    with cp.cuda.Device(device.index):
        it = mod.CpIntegrator(cloth)  # copies the positions and velocities given
        start_x, start_v = it.positions.copy(), it.velocities.copy()
        pairs = it.spring_indices.reshape((cloth.num_springs, 2))
    dt, substeps = frame(cell.p)

    def reset() -> None:
        with cp.cuda.Device(device.index):
            it.positions[...] = start_x
            it.velocities[...] = start_v
            it.forces[...] = 0.0

    def run() -> None:  # CpIntegrator.simulate's calls, without its read-back
        with cp.cuda.Device(device.index):
            for _ in range(substeps):
                mod.eval_springs(it.positions, it.velocities, pairs, it.spring_lengths, it.spring_stiffness,
                                 it.spring_damping, it.forces)
                mod.integrate_particles(it.positions, it.velocities, it.forces, it.inv_mass, dt / substeps)

    def end_to_end() -> None:
        with cp.cuda.Device(device.index):
            it.simulate(dt, substeps)

    def outputs() -> dict:
        with cp.cuda.Device(device.index):
            return state(cp.asnumpy(it.positions), cp.asnumpy(it.velocities), x0, v0)

    return Launch(run=run, outputs=outputs, reset=reset, end_to_end=end_to_end,
                  launch_shape={"call": f"cupy {script}: CpIntegrator (cupyx.scatter_add)",
                                "springs": cloth.num_springs})


def setup_jax(cell: Cell, device, inputs: dict) -> Launch:
    """benchmark_cloth_jax.py's JxIntegrator prints `self.positions.device_buffer.device()`, an
    attribute jax removed (0.4.x); and its eval_springs drops the results of `f.at[i].add(...)`
    (jax arrays are immutable), so even where it runs it computes no spring force. The script is
    run as shipped: where its constructor fails, the cell is skipped with that error and this
    reason; where it runs, the check reports what it computed."""
    import jax

    script = SCRIPTS["jax"]
    require_benchmark_cell(cell.p, inputs, script)
    mod = warp_examples.load(script)
    x0, v0 = inputs["x"], inputs["v"]
    cloth = example_cloth(cell.p["dim"], x0, v0)
    with jax.default_device(device.dev):
        try:
            it = mod.JxIntegrator(cloth)
        except AttributeError as exc:
            raise Skip(f"warp's {script} does not run on jax {jax.__version__}: JxIntegrator() raised "
                       f"AttributeError ({exc}); its eval_springs also discards its .at[].add results, so it "
                       "would compute no spring force") from exc
    start = (it.positions, it.velocities)
    dt, substeps = frame(cell.p)

    def reset() -> None:
        it.positions, it.velocities = start

    def run() -> None:
        with jax.default_device(device.dev):
            it.simulate(dt, substeps)  # returns np.array(positions): synchronised

    def outputs() -> dict:
        return state(np.asarray(it.positions), np.asarray(it.velocities), x0, v0)

    return Launch(run=run, outputs=outputs, reset=reset, end_to_end=run,
                  launch_shape={"call": f"jax {script}: JxIntegrator.simulate", "springs": cloth.num_springs})
