"""particles in NVIDIA Warp (kernels/particles/particles_warp.py), on the plan every language shares;
and the warp-example baseline: one step of Warp's own, unmodified examples/core/example_dem.py.

Warp runs a CPU kernel on one thread (effective block_dim 1): local_size means nothing there (the
harness runs the first value swept). The sorted grid's build is the shared one
(gpgpu/workloads/shared/uniform_grid_warp.py) from the cell ids this workload's grid_cells writes."""

from __future__ import annotations

from typing import Any

import numpy as np

from gpgpu.backends import kernelsrc, occupancy
from gpgpu.workloads.shared import uniform_grid_warp as uniform_grid
from gpgpu.workloads.shared import warp_examples
from gpgpu.workloads.shared.stepping import step_launch
from gpgpu.workloads.common import require_local_size
from gpgpu.workloads.particles.geometry import (
    Plan,
    cell_list_bytes,
    own_traffic,
    pack_state,
    param_values,
    plan,
    require_fits,
    stored_shape,
    unpack_state,
)
from gpgpu.workloads.particles import model as particle_model
from gpgpu.workloads.spec import Cell, Launch

KERNELS = "particles/particles_warp.py"
VARIANTS = ("brute-force", "atomic-cells", "sorted-grid")


def _kernels():
    return kernelsrc.warp_module(KERNELS)


def params_struct(kernels, pl: Plan):
    """The Params struct from the plan's parameter values."""
    import warp as wp

    values = param_values(pl.model, pl.capacity, pl.write_counts)
    prm = kernels.Params()
    for name in ("n", "grid", "capacity", "write_counts", "walls", "collider"):
        setattr(prm, name, int(values[name]))
    for name in ("dt", "radius", "diam", "diam2", "inv_diam", "half_g", "limit", "drag", "spring", "damping",
                 "shear", "restitution", "col_r"):
        setattr(prm, name, float(values[name]))
    prm.gravity = wp.vec3(values["gx"], values["gy"], values["gz"])
    prm.wind = wp.vec3(values["wx"], values["wy"], values["wz"])
    prm.centre = wp.vec3(values["cx"], values["cy"], values["cz"])
    return prm


# ---- one step ---------------------------------------------------------------------------------
class Stepper:
    def __init__(self, device, pl: Plan):
        import warp as wp

        self.wp, self.device, self.pl = wp, device, pl
        info = device.info
        if info.kind != "cpu":
            require_local_size(pl.local_size, info.max_work_group_size, "Warp's CUDA block limit")
        self.kernels = k = _kernels()
        self.dtype = k.LAYOUTS["soa" if pl.soa else "aos"]
        self.prm = params_struct(k, pl)
        n = max(pl.n, 1)
        self.counts = device.empty((n,), np.uint32)
        self.overflow = None
        if pl.variant == "atomic-cells":
            require_fits(cell_list_bytes(pl), info.max_alloc_bytes, f"capacity={pl.capacity} cell lists")
            self.count = device.empty((pl.model.cells,), np.uint32)
            self.items = device.empty((pl.model.cells * pl.capacity,), np.uint32)
            self.overflow = device.empty((1,), np.uint32)
        if pl.variant == "sorted-grid":
            self.grid = uniform_grid.grid_buffers(device, pl.n, pl.model.cells)
            self.sorted = self.state() if pl.reorder else None
        self._commands: dict[tuple[int, ...], list] = {}
        self.block_dim = device.effective_block_dim(pl.local_size)

    def state(self) -> tuple[Any, Any]:
        wp, pl = self.wp, self.pl
        shape = stored_shape(max(pl.n, 1), pl.soa)[0]
        return tuple(wp.empty(shape, dtype=self.dtype, device=self.device.dev) for _ in range(2))

    def upload(self, x: np.ndarray, v: np.ndarray) -> tuple[Any, Any]:
        wp = self.wp
        return tuple(wp.array(pack_state(a, self.pl.soa), dtype=self.dtype, device=self.device.dev) for a in (x, v))

    def poison(self, pair) -> None:
        for a in pair:
            a.fill_(self.dtype(np.nan) if self.dtype is float else self.dtype(np.nan, np.nan, np.nan, np.nan))

    def commands(self, src, dst) -> list:
        """The step from src into dst as recorded launches (cached per buffer pair)."""
        key = (*map(id, src), *map(id, dst))
        if key not in self._commands:
            self._commands[key] = self._record(src, dst)
        return self._commands[key]

    def _record(self, src, dst) -> list:
        pl, k, dev, prm = self.pl, self.kernels, self.device, self.prm
        (pos, vel), (pos_out, vel_out) = src, dst
        dim, bd = pl.n, pl.local_size
        out = [pos_out, vel_out, self.counts]
        if pl.variant == "brute-force":
            return [dev.launch(k.collide_brute, dim, [pos, vel, *out, prm], bd).launch]
        if pl.variant == "atomic-cells":
            binning = dev.launch(k.bin_atomic, dim, [pos, self.count, self.items, self.overflow, prm], bd)
            collide = dev.launch(k.collide_cells, dim, [pos, vel, *out, self.count, self.items, prm], bd)
            return [self.count.zero_, self.overflow.zero_, binning.launch, collide.launch]
        cells = dev.launch(k.grid_cells, dim, [pos, self.grid.cell_of, prm], bd)
        commands = uniform_grid.build_sorted_grid(dev, dim, bd, cells.launch, self.grid)
        order, start = self.grid.order, self.grid.cell_start
        if pl.reorder:
            spos, svel = self.sorted
            commands.append(dev.launch(k.reorder, dim, [pos, vel, order, spos, svel, prm], bd).launch)
            commands.append(dev.launch(k.collide_sorted, dim, [spos, svel, *out, order, start, prm, 1], bd).launch)
        else:
            commands.append(dev.launch(k.collide_sorted, dim, [pos, vel, *out, order, start, prm, 0], bd).launch)
        return commands

    def enqueue(self, src, dst) -> None:
        for command in self.commands(src, dst):
            command()

    def read(self, pair) -> dict[str, np.ndarray]:
        n, soa = self.pl.n, self.pl.soa
        flat = [np.asarray(a.numpy(), np.float32).reshape(-1)[: (3 * n if soa else 4 * n)].copy() for a in pair]
        out = {"x": unpack_state(flat[0], n, soa), "v": unpack_state(flat[1], n, soa),
               "overflow": self.overflow.numpy().copy() if self.overflow is not None else np.zeros(1, np.uint32)}
        if self.pl.write_counts:
            out["counts"] = self.counts.numpy()[:n].copy()
        return out

    def grid_arrays(self) -> dict[str, np.ndarray]:
        return uniform_grid.download(self.grid, self.pl.n)


def make_stepper(device, pl: Plan, x: np.ndarray | None = None, loop_margin: int = 1) -> Stepper:
    """The stepper for a plan (`x` and `loop_margin` size GLSL's loops; unused here)."""
    return Stepper(device, pl)


def setup(cell: Cell, device, inputs: dict) -> Launch:
    pl = plan(cell)
    st = Stepper(device, pl)
    return step_launch(device, st, inputs, own_traffic(pl),
                       occupancy.describe(device.info, pl.local_size, None, 0, block_dim=st.block_dim),
                       {**pl.launch_shape(), "block_dim": st.block_dim}, recorded=True)


# ---- warp-example: Warp's own example_dem, unmodified ----------------------------------------------
EXAMPLE = "examples/core/example_dem.py"
GRID_DIM = 128  # the example's HashGrid(128, 128, 128)


def setup_example(cell: Cell, device, inputs: dict) -> Launch:
    """One step of Warp's example_dem on this cell's particles: its HashGrid built at its own cell
    size (5 radii), its apply_forces (cohesive contacts, friction and ground, queried within 5
    radii) and integrate kernels, launched as its simulate() launches them, with its constants
    (stiffness, damping, friction, mass, dt: read off an Example) and this cell's n, state and
    radius r. Its model is not ours (no walls, collider or wind; cohesion), so the check asks
    only that its state stays finite: a timing baseline. Each timed step starts from the cell's
    state (`reset`, untimed), since the example's kernels update x and v in place.

    The example itself rebuilds its grid once a frame of 64 substeps, which its 5-radius query
    margin allows; this cell builds it every step, as every grid variant of ours does."""
    import warp as wp

    mod = warp_examples.load(EXAMPLE)
    n = int(cell.p["n"])
    radius = particle_model.model_for(cell.p).radius
    with wp.ScopedDevice(device.dev):
        ex = mod.Example(stage_path=None)  # its constants; its own particles are replaced below
        x0 = wp.array(inputs["x"], dtype=wp.vec3)
        v0 = wp.array(inputs["v"], dtype=wp.vec3)
        x, v, f = wp.empty_like(x0), wp.empty_like(v0), wp.zeros_like(v0)
        grid = wp.HashGrid(GRID_DIM, GRID_DIM, GRID_DIM)
    cell_size = radius * (ex.grid_cell_size / ex.point_radius)
    gravity = (0.0, -9.8, 0.0)  # the example passes this literal to integrate

    def reset() -> None:
        wp.copy(x, x0)
        wp.copy(v, v0)

    def step() -> None:
        grid.build(x, cell_size)
        wp.launch(mod.apply_forces, dim=n, inputs=[grid.id, x, v, f, radius, ex.k_contact, ex.k_damp,
                                                   ex.k_friction, ex.k_mu], device=device.dev)
        wp.launch(mod.integrate, dim=n, inputs=[x, v, f, gravity, ex.sim_dt, ex.inv_mass], device=device.dev)

    reset()
    step()  # loads the example's module, untimed
    device.synchronize()

    def outputs() -> dict:
        return {"x": x.numpy().copy(), "v": v.numpy().copy(), "own_state": True}

    return Launch(run=step, outputs=outputs, reset=reset,
                  launch_shape={"call": f"warp {EXAMPLE}: HashGrid.build (cell {ex.grid_cell_size / ex.point_radius:g} "
                                        "radii) + apply_forces + integrate", "n": n, "radius": radius})


IMPLEMENTATIONS = {**{name: setup for name in VARIANTS}, "warp-example": setup_example}
