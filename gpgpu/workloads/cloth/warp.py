"""cloth in NVIDIA Warp (kernels/cloth/cloth_warp.py), on the launch geometry every language shares.

launch=each: every substep's kernels launched with wp.launch and their argument lists, as
benchmark_cloth_warp.py does. launch=replay: the frame's launches captured once into a CUDA graph
(wp.ScopedCapture) and replayed with wp.capture_launch; graph capture needs a CUDA device, so on
Warp's CPU device replay is skipped with that reason.

Warp runs a CPU kernel on one thread (effective block_dim 1): local_size and group mean nothing
there (the harness runs the first value swept). On CUDA a 1-D kernel's block is local_size threads
and the stencil's is group's width x height threads of a launch Warp linearises row by row.
xpbd: predict, one launch per colour (dim = its spring count, its first spring as an argument),
velocity: 288 launches a frame, what a CUDA graph (launch=replay) is for on a GPU.
"""

from __future__ import annotations

from typing import Callable

import numpy as np

from gpgpu.backends import kernelsrc, occupancy
from gpgpu.errors import Skip
from gpgpu.workloads.cloth import benchmark_scripts, gravity_of, model
from gpgpu.workloads.cloth.geometry import (
    check_launch,
    constants,
    final,
    from_layout,
    own_traffic,
    pingpong,
    plan,
    to_layout,
)
from gpgpu.workloads.spec import Cell, Launch

KERNELS = "cloth/cloth_warp.py"


def model_struct(module, pl):
    """The Model struct argument: the float32 constants of geometry.constants."""
    import warp as wp

    c = constants(pl)
    p = module.Model()
    p.ke, p.kd, p.dt, p.gravity = (float(np.float32(c[k])) for k in ("KE", "KD", "DT", "GRAVITY"))
    p.rest_struct, p.rest_shear, p.rest_bend = (float(np.float32(c[k])) for k in
                                                ("REST_STRUCT", "REST_SHEAR", "REST_BEND"))
    p.centre = wp.vec3(c["SPHERE_X"], c["SPHERE_Y"], c["SPHERE_Z"])
    p.radius = float(np.float32(c["SPHERE_R"]))
    p.dim, p.n, p.m = pl.dim, pl.n, pl.springs
    p.alpha_tilde, p.inv_dt = (float(np.float32(c[k])) for k in ("ALPHA_TILDE", "INV_DT"))
    return p


def setup(cell: Cell, device, inputs: dict) -> Launch:
    return prepare(cell, device, inputs)[0]


def prepare(cell: Cell, device, inputs: dict) -> tuple[Launch, Callable[[], None]]:
    """The cell's Launch, and `carry`: copies the state after a frame into the initial arrays, so
    the next frame goes on from it (what a simulation steps with)."""
    import warp as wp

    module = kernelsrc.warp_module(KERNELS)
    info = device.info
    pl = plan(cell, gravity_of(inputs))
    if pl.replay and not device.is_cuda:
        raise Skip("Warp's graph capture (wp.ScopedCapture) needs a CUDA device: warp:cpu launches each kernel "
                   "as a call, there is nothing to record")
    if info.kind != "cpu":
        check_launch(pl, info.max_work_group_size, info.max_work_item_sizes, info.local_mem_bytes,
                     "Warp's CUDA block limit")
    scatter = cell.variant == "scatter-atomic"
    kernels = module.kernels(pl.soa, pl.collide, pl.fused, scatter)
    p = model_struct(module, pl)
    n = pl.n

    def state_array(host: np.ndarray | None):
        flat = device.empty((4 * n,), np.float32)
        if host is None:
            flat.fill_(float("nan"))  # poisoned: a particle nobody writes fails the check
        else:
            device.fill(flat, to_layout(host, pl.soa))
        return flat, (flat if pl.soa else device.view(flat, wp.vec4))

    flat_x0, x0 = state_array(inputs["x"])
    flat_v0, v0 = state_array(inputs["v"])
    pairs = [(state_array(None), state_array(None)) for _ in range(2)]
    forces = device.empty((4 * n,), np.float32)
    forces.zero_()
    topology = topology_arrays(device, cell.variant, pl.dim)
    block_1d = device.effective_block_dim(pl.local_size)
    block_2d = device.effective_block_dim(pl.group[0] * pl.group[1])
    block_integrate = device.effective_block_dim(pl.integrate_group)

    launches = []  # (kernel, dim, inputs, block_dim)
    for src, dst in pingpong(pl.substeps):
        xs, vs = (x0, v0) if src < 0 else (pairs[src][0][1], pairs[src][1][1])
        xd, vd = pairs[dst][0][1], pairs[dst][1][1]
        if cell.variant == "xpbd":
            offsets = model.colouring(pl.dim)[2]
            launches.append((kernels["xpbd_predict"], n, [xs, vs, xd, p], block_integrate))
            for begin, end in zip(offsets[:-1], offsets[1:]):
                launches.append((kernels["xpbd_colour"], int(end - begin), [xd, *topology, int(begin), p], block_1d))
            launches.append((kernels["xpbd_velocity"], n, [xs, vs, xd, vd, p], block_integrate))
            continue
        if scatter:
            launches.append((kernels["springs_scatter"], pl.springs, [xs, vs, *topology, forces, p], block_1d))
        elif cell.variant == "gather-csr":
            launches.append((kernels["gather_csr"], n, [xs, vs, *topology, xd, vd, forces, p], block_1d))
        else:
            launches.append((kernels["stencil"], (pl.dim, pl.dim), [xs, vs, xd, vd, forces, p], block_2d))
        if scatter or not pl.fused:
            launches.append((kernels["integrate"], n, [xs, vs, forces, xd, vd, p], block_integrate))
    for kernel, _, _, block in launches:
        device.build(kernel, block_dim=block)

    def each() -> None:
        for kernel, dim, args, block in launches:
            wp.launch(kernel, dim=dim, inputs=args, device=device.dev, block_dim=block)

    if pl.replay:
        each()  # loads every module on the device before the capture
        device.synchronize()
        with wp.ScopedCapture(device=device.dev) as capture:
            each()
        run = ReplayedGraph(capture.graph, launches)
    else:
        run = each

    out_x, out_v = pairs[final(pl.substeps)][0][0], pairs[final(pl.substeps)][1][0]
    positions = np.empty(4 * n, np.float32)

    def end_to_end() -> None:
        run()
        device.download(out_x, (4 * n,), np.float32, out=positions)  # the frame's read-back

    def carry() -> None:
        wp.copy(flat_x0, out_x)
        wp.copy(flat_v0, out_v)

    local = block_2d if pl.stencil else block_1d
    return Launch(
        run=run,
        outputs=lambda: {"x": from_layout(device.download(out_x, (4 * n,), np.float32), n, pl.soa),
                         "v": from_layout(device.download(out_v, (4 * n,), np.float32), n, pl.soa)},
        end_to_end=end_to_end,
        own_traffic=own_traffic(pl),
        occupancy=occupancy.describe(info, local, None, 0, block_dim=local),
        launch_shape={**pl.launch_shape(), "block_dim": local,
                      "replay": "CUDA graph (wp.ScopedCapture, wp.capture_launch)" if pl.replay else False,
                      **({"atomics": "wp.atomic_add"} if scatter else {})},
    ), carry


class ReplayedGraph:
    """A captured CUDA graph, called to replay it. The graph holds raw device pointers and nothing
    else, so the arrays that only its launches read (the topology, the forces) live here as long as
    it does: freed, a replay reads freed memory (CUDA error 700 on an H100, 2026-12-24)."""

    def __init__(self, graph, launches: list) -> None:
        import warp as wp

        self.graph, self.launches, self._capture_launch = graph, launches, wp.capture_launch

    def __call__(self) -> None:
        self._capture_launch(self.graph)


def topology_arrays(device, variant: str, dim: int) -> list:
    """scatter: the spring list (flat int32 pairs) and rest lengths; gather-csr: row offsets,
    neighbours and rest lengths; the stencil none."""
    import warp as wp

    def put(host: np.ndarray):
        array = device.empty(host.shape, host.dtype)
        wp.copy(array, wp.array(host, device="cpu", copy=False))
        device.synchronize()
        return array

    if variant == "scatter-atomic":
        pairs, kinds = model.springs(dim)
        return [put(pairs.reshape(-1).astype(np.int32)), put(model.rest_lengths(kinds))]
    if variant == "gather-csr":
        rows, cols, kinds = model.csr(dim)
        return [put(rows.astype(np.int32)), put(cols.astype(np.int32)), put(model.rest_lengths(kinds))]
    if variant == "xpbd":
        pairs, kinds, _ = model.colouring(dim)
        return [put(pairs.reshape(-1).astype(np.int32)), put(model.rest_lengths(kinds))]
    return []


IMPLEMENTATIONS = {**{name: setup for name in ("scatter-atomic", "gather-csr", "stencil", "xpbd")},
                   "warp-example": benchmark_scripts.setup_warp}  # benchmark_cloth_warp.py's WpIntegrator
UNSUPPORTED = {"stencil-local": "not written for Warp: Warp has no addressable shared memory in SIMT kernels, only "
                                "block-wide tiles (a halo tile would be a 2-D wp.tile_load per block read back "
                                "element by element, one thread per block on warp:cpu); the stencil variant reads "
                                "its neighbours through the cache"}
