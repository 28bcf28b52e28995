"""sph in NVIDIA Warp (kernels/sph/sph_warp.py), on the plan every language shares; and the
warp-example baseline: one substep of Warp's own, unmodified examples/core/example_sph.py.

Warp runs a CPU kernel on one thread (effective block_dim 1): local_size means nothing there (the
harness runs the first value swept). The grid-counting build is the shared one
(gpgpu/workloads/shared/uniform_grid_warp.py) from the cell ids grid_cells writes; grid-radix
sorts (cell id, index) pairs with Warp's own wp.utils.radix_sort_pairs."""

from __future__ import annotations

from typing import Any

import numpy as np

from gpgpu.backends import kernelsrc, occupancy
from gpgpu.errors import Skip
from gpgpu.workloads.common import require_local_size
from gpgpu.workloads.shared import uniform_grid_warp as uniform_grid
from gpgpu.workloads.shared import warp_examples
from gpgpu.workloads.shared.stepping import step_launch
from gpgpu.workloads.spec import Cell, Launch
from gpgpu.workloads.sph import model as sph_model
from gpgpu.workloads.sph.geometry import Plan, own_traffic, pack, param_values, plan, require_fits

KERNELS = "sph/sph_warp.py"
VARIANTS = ("brute-force", "grid-counting", "grid-radix", "atomic-buckets")


def _kernels():
    return kernelsrc.warp_module(KERNELS)


def params_struct(kernels, pl: Plan):
    import warp as wp

    values = param_values(pl.model, pl.capacity, pl.write_counts)
    prm = kernels.Params()
    for name in ("n", "gx", "gy", "gz", "reach", "walls", "write_counts", "capacity", "morton", "mask_x", "mask_y",
                 "mask_z"):
        setattr(prm, name, int(values[name]))
    for name in ("h", "h2", "c6", "cs", "cv", "k", "rho0", "dt", "inv_cell", "e"):
        setattr(prm, name, float(values[name]))
    prm.gravity = wp.vec3(values["grav_x"], values["grav_y"], values["grav_z"])
    prm.lo = wp.vec3(values["lo_x"], values["lo_y"], values["lo_z"])
    prm.hi = wp.vec3(values["hi_x"], values["hi_y"], values["hi_z"])
    return prm


class Stepper:
    def __init__(self, device, pl: Plan):
        import warp as wp

        self.wp, self.device, self.pl = wp, device, pl
        info = device.info
        if info.kind != "cpu":
            require_local_size(pl.local_size, info.max_work_group_size, "Warp's CUDA block limit")
        self.kernels = _kernels()
        self.prm = params_struct(self.kernels, pl)
        n = max(pl.n, 1)
        self.xr = wp.empty(n, dtype=wp.vec4, device=device.dev)
        self.counts = device.empty((n,), np.uint32)
        self.overflow = None
        if pl.variant == "atomic-buckets":
            require_fits(4 * pl.model.cells * pl.capacity, info.max_alloc_bytes, f"capacity={pl.capacity} buckets")
            self.count = device.empty((pl.model.cells,), np.uint32)
            self.items = device.empty((pl.model.cells * pl.capacity,), np.uint32)
            self.overflow = device.empty((1,), np.uint32)
        if pl.variant == "grid-counting":
            self.grid = uniform_grid.grid_buffers(device, pl.n, pl.model.cells)
        if pl.variant == "grid-radix":
            self.radix = RadixBuild(device, pl)
        if pl.variant in ("grid-counting", "grid-radix"):
            self.sorted = self.state() if pl.reorder else None
        self._commands: dict[tuple[int, ...], list] = {}
        self.block_dim = device.effective_block_dim(pl.local_size)

    def state(self) -> tuple[Any, Any]:
        wp, n = self.wp, max(self.pl.n, 1)
        return tuple(wp.empty(n, dtype=wp.vec4, device=self.device.dev) for _ in range(2))

    def upload(self, x: np.ndarray, v: np.ndarray) -> tuple[Any, Any]:
        wp = self.wp
        return tuple(wp.array(pack(a), dtype=wp.vec4, device=self.device.dev) for a in (x, v))

    def poison(self, pair) -> None:
        for a in pair:
            a.fill_(self.wp.vec4(np.nan, np.nan, np.nan, np.nan))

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
        if pl.variant == "brute-force":
            return [dev.launch(k.density_brute, dim, [pos, self.xr, self.counts, prm], bd).launch,
                    dev.launch(k.force_brute, dim, [self.xr, vel, pos_out, vel_out, prm], bd).launch]
        if pl.variant == "atomic-buckets":
            buckets = [self.count, self.items]
            return [self.count.zero_, self.overflow.zero_,
                    dev.launch(k.bin_atomic, dim, [pos, *buckets, self.overflow, prm], bd).launch,
                    dev.launch(k.density_buckets, dim, [pos, *buckets, self.xr, self.counts, prm], bd).launch,
                    dev.launch(k.force_buckets, dim, [self.xr, vel, *buckets, pos_out, vel_out, prm], bd).launch]
        if pl.variant == "grid-radix":
            commands = self.radix.commands(dev, k, pos, prm, bd)
            order, start = self.radix.order, self.radix.cell_start
        else:
            cells = dev.launch(k.grid_cells, dim, [pos, self.grid.cell_of, prm], bd)
            commands = uniform_grid.build_sorted_grid(dev, dim, bd, cells.launch, self.grid)
            order, start = self.grid.order, self.grid.cell_start
        if pl.reorder:
            spos, svel = self.sorted
            commands.append(dev.launch(k.reorder, dim, [pos, vel, order, spos, svel, prm], bd).launch)
            pos, vel = spos, svel
        flag = int(pl.reorder)
        commands.append(dev.launch(k.density_rows, dim, [pos, order, start, self.xr, self.counts, prm, flag],
                                   bd).launch)
        commands.append(dev.launch(k.force_rows, dim, [self.xr, vel, order, start, pos_out, vel_out, prm, flag],
                                   bd).launch)
        return commands

    def enqueue(self, src, dst) -> None:
        for command in self.commands(src, dst):
            command()

    def read(self, pair) -> dict[str, np.ndarray]:
        n = self.pl.n
        xo, vo = (np.asarray(a.numpy(), np.float32)[:n] for a in pair)
        out = {"x": xo[:, :3].copy(), "v": vo[:, :3].copy(), "rho": xo[:, 3].copy(),
               "overflow": self.overflow.numpy().copy() if self.overflow is not None else np.zeros(1, np.uint32)}
        if self.pl.write_counts:
            out["counts"] = self.counts.numpy()[:n].copy()
        return out

    def grid_arrays(self) -> dict[str, np.ndarray]:
        if self.pl.variant == "grid-radix":
            return {"order": self.radix.order.numpy()[:self.pl.n].copy(),
                    "cell_start": self.radix.cell_start.numpy().copy()}
        return uniform_grid.download(self.grid, self.pl.n)


class RadixBuild:
    """grid-radix's build in Warp: wp.utils.radix_sort_pairs (stable; CUB's radix sort on CUDA,
    Warp's own on the CPU) of (cell id, index) pairs over the bits of the largest cell id, then
    cell_start by a binary search per cell. order / cell_start mean what the counting sort's do."""

    def __init__(self, device, pl: Plan):
        n = max(pl.n, 1)
        self.n, self.cells = pl.n, pl.model.cells
        self.bits = max(1, (self.cells - 1).bit_length())
        self.keys = device.empty((2 * n,), np.uint32)  # radix_sort_pairs wants room for 2 n
        self.values = device.empty((2 * n,), np.uint32)
        self.order = self.values[:n]
        self.cell_start = device.empty((self.cells + 1,), np.uint32)

    def commands(self, dev, k, pos, prm, block_dim: int) -> list:
        import warp as wp

        keys = dev.launch(k.radix_keys, self.n, [pos, self.keys, self.values, prm], block_dim)
        starts = dev.launch(k.radix_cell_start, self.cells + 1, [self.keys, self.cell_start, self.n, self.cells],
                            block_dim)
        return [keys.launch, lambda: wp.utils.radix_sort_pairs(self.keys, self.values, self.n, 0, self.bits),
                starts.launch]


def make_stepper(device, pl: Plan, x: np.ndarray | None = None, loop_margin: int = 1) -> Stepper:
    """The stepper for a plan (`x` and `loop_margin` size GLSL's loops; unused here)."""
    return Stepper(device, pl)


def setup(cell: Cell, device, inputs: dict) -> Launch:
    pl = plan(cell)
    st = Stepper(device, pl)
    return step_launch(device, st, inputs, own_traffic(pl),
                       occupancy.describe(device.info, pl.local_size, None, 0, block_dim=st.block_dim),
                       {**pl.launch_shape(), "block_dim": st.block_dim}, recorded=True)


# ---- warp-example: Warp's own example_sph, unmodified ----------------------------------------------
EXAMPLE = "examples/core/example_sph.py"
last_example = None  # the latest Example set up (tests)


def example_module():
    """warp/examples/core/example_sph.py of the installed warp, loaded from its file."""
    return warp_examples.load(EXAMPLE)


def setup_example(cell: Cell, device, inputs: dict) -> Launch:
    """One substep of Example.step (grid build, density, acceleration, bounds, kick, drift) at the
    example's own parameters, with its particle count set to the cell's n (62,500 is its own): the
    same launches its step loop makes, recorded once. The state is the example's own (its lattice
    and jitter): the check only asks it to stay finite."""
    import warp as wp

    if str(cell.p.get("scene")) != "warp-example":
        raise Skip("warp-example runs Warp's example_sph at its own parameters: scene=warp-example only")
    n = int(cell.p["n"])
    if n > sph_model.WARP_N:
        raise Skip(f"warp-example: the example's lattice (25 x 100 x 25) holds {sph_model.WARP_N} particles, "
                   f"not {n} (its initializer wraps around beyond)")
    mod = example_module()
    with wp.ScopedDevice(device.dev):
        ex = mod.Example(stage_path=None)
    if n != ex.n:
        # Example computes n = int(80 * 20 * 20 / 0.8^3) = 62,499 (the float quotient is just below
        # 62,500): its own initializer, run at the cell's n, places the same lattice points plus the rest
        ex.n = n
        ex.x = wp.empty(n, dtype=wp.vec3, device=device.dev)
        wp.launch(mod.initialize_particles, dim=n, inputs=[ex.x, ex.smoothing_length, ex.width, ex.height, ex.length],
                  device=device.dev)
        ex.v, ex.rho, ex.a = (wp.zeros(n, dtype=t, device=device.dev) for t in (wp.vec3, float, wp.vec3))

    def substep() -> None:
        ex.grid.build(ex.x, ex.smoothing_length)
        wp.launch(mod.compute_density, dim=ex.n, inputs=[ex.grid.id, ex.x, ex.rho, ex.density_normalization,
                                                         ex.smoothing_length], device=device.dev)
        wp.launch(mod.get_acceleration, dim=ex.n,
                  inputs=[ex.grid.id, ex.x, ex.v, ex.rho, ex.a, ex.isotropic_exp, ex.base_density, ex.gravity,
                          ex.pressure_normalization, ex.viscous_normalization, ex.smoothing_length],
                  device=device.dev)
        wp.launch(mod.apply_bounds, dim=ex.n, inputs=[ex.x, ex.v, ex.damping_coef, ex.width, ex.height, ex.length],
                  device=device.dev)
        wp.launch(mod.kick, dim=ex.n, inputs=[ex.v, ex.a, ex.dt], device=device.dev)
        wp.launch(mod.drift, dim=ex.n, inputs=[ex.x, ex.v, ex.dt], device=device.dev)

    substep()  # builds the modules, untimed
    device.synchronize()
    global last_example
    last_example = ex  # tests compare its rho and a with the reference

    def outputs() -> dict:
        return {"x": ex.x.numpy()[:n].copy(), "own_state": True, "overflow": np.zeros(1, np.uint32)}

    return Launch(run=substep, outputs=outputs,
                  launch_shape={"call": "warp examples/core/example_sph.py: one substep of Example.step "
                                        "(HashGrid build, compute_density, get_acceleration, apply_bounds, kick, "
                                        "drift)", "n": n})


IMPLEMENTATIONS = {**{name: setup for name in VARIANTS}, "warp-example": setup_example}
UNSUPPORTED: dict[str, str] = {}
