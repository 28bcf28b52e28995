"""cloth in GLSL compute (kernels/cloth/cloth.comp), on the launch geometry every language shares.

launch=each: every dispatch binds its storage buffers (glBindBufferBase for each one it reads or
writes) to the program's fixed binding points, dispatches and checks glGetError, then a
glMemoryBarrier: what a host loop over substeps does (the shaders take no uniforms: everything is
compiled in). launch=replay: every
buffer of the frame has a binding point of its own (the initial state, both halves of the
ping-pong, the forces, the topology), each (kernel, source, destination) its own program with those
points compiled in, so a frame binds the nine buffers once and is then the bare sequence of
glUseProgram + glDispatchCompute + glMemoryBarrier, one glGetError at the end. GL has no command
recording for compute (no display lists, no command buffers), so this is as close to a replay as it
offers; the bindings are made again each frame because any other GL user (the renderer, the next
cell) may rebind those points in between.

Float atomics for scatter-atomic: GL_NV_shader_atomic_float or GL_EXT_shader_atomic_float's
atomicAdd on a float in a storage buffer; without either, core GLSL has none and the variant is
skipped with that reason.

xpbd (prepare_xpbd): a program per colour with its spring range compiled in (COLOUR_BEGIN,
COLOUR_COUNT: no uniforms, as everywhere here), the predict and velocity programs, a barrier after
every dispatch; replay as above, with its own eight binding points.
"""

from __future__ import annotations

from typing import Callable

import numpy as np

from gpgpu.backends import occupancy
from gpgpu.errors import Skip
from gpgpu.workloads.cloth import gravity_of, model
from gpgpu.workloads.cloth.geometry import (
    check_launch,
    defines,
    final,
    from_layout,
    local_bytes,
    own_traffic,
    pingpong,
    plan,
    to_layout,
)
from gpgpu.workloads.spec import Cell, Launch

KERNEL_FILE = "cloth/cloth.comp"
ENTRIES = {"scatter-atomic": "KERNEL_SCATTER", "gather-csr": "KERNEL_GATHER_CSR", "stencil": "KERNEL_STENCIL",
           "stencil-local": "KERNEL_STENCIL_LOCAL"}
FIXED = {"B_X_IN": 0, "B_V_IN": 1, "B_X_OUT": 2, "B_V_OUT": 3, "B_F": 4, "B_TOPO0": 5, "B_TOPO1": 6}
# replay: a binding point per buffer: the initial state (-1), the two halves of the pair, f, topology
REPLAY_POINTS = {"x": {-1: 0, 0: 2, 1: 4}, "v": {-1: 1, 0: 3, 1: 5}, "f": 6, "topo": (7, 8)}
BINDINGS_NEEDED = 9
GL_MAX_SHADER_STORAGE_BUFFER_BINDINGS = "GL_MAX_SHADER_STORAGE_BUFFER_BINDINGS"


def float_atomics(info) -> int:
    """1: GL_NV_shader_atomic_float, 2: GL_EXT_shader_atomic_float, 0: neither."""
    if "GL_NV_shader_atomic_float" in info.extensions:
        return 1
    return 2 if "GL_EXT_shader_atomic_float" in info.extensions else 0


def setup(cell: Cell, device, inputs: dict) -> Launch:
    return prepare(cell, device, inputs)[0]


def prepare(cell: Cell, device, inputs: dict) -> tuple[Launch, Callable[[], None]]:
    """The cell's Launch, and `carry`: copies the state after a frame into the initial buffers, so
    the next frame goes on from it (what a simulation steps with)."""
    info = device.info
    pl = plan(cell, gravity_of(inputs))
    if pl.xpbd:
        return prepare_xpbd(cell, device, inputs, pl)
    shared = check_launch(pl, info.max_work_group_size, info.max_work_item_sizes, info.local_mem_bytes,
                          "GL_MAX_COMPUTE_WORK_GROUP_INVOCATIONS")
    scatter = cell.variant == "scatter-atomic"
    atomics = float_atomics(info) if scatter else 0
    if scatter and not atomics:
        raise Skip(f"{info.name} has neither GL_NV_shader_atomic_float nor GL_EXT_shader_atomic_float: core GLSL "
                   "has no float atomics, so the per-spring scatter cannot be written")
    if pl.replay:
        bindings = int(device.ctx.info.get(GL_MAX_SHADER_STORAGE_BUFFER_BINDINGS, 0) or 0)
        if bindings < BINDINGS_NEEDED:
            raise Skip(f"replay binds the frame's {BINDINGS_NEEDED} buffers at once; {info.name} has "
                       f"{bindings} storage-buffer binding points")
    n = pl.n
    base = {**defines(pl), "FUSED": int(pl.fused), "CLEAR_FORCES": int(scatter), "FLOAT_ATOMICS": atomics}
    for name in ("x", "v"):
        device.check_storage(16 * n, f"the {name} state")

    def program(entry: str, points: dict[str, int], local_size: int = pl.local_size):
        return device.build(KERNEL_FILE, {**base, entry: 1, **points, "LOCAL_SIZE": local_size},
                            local_bytes(pl) if entry == "KERNEL_STENCIL_LOCAL" else 0)

    x_init = device.input_buffer(to_layout(inputs["x"], pl.soa), "copy")
    v_init = device.input_buffer(to_layout(inputs["v"], pl.soa), "copy")
    state = {("x", -1): x_init.arg, ("v", -1): v_init.arg}
    for half in (0, 1):
        for name in ("x", "v"):
            state[(name, half)] = device.empty((4 * n,), np.float32)
            device.fill_uint(state[(name, half)], 0xFFFFFFFF, 4 * n)  # poisoned: NaN
    forces = device.empty((4 * n,), np.float32)
    device.fill(forces, 0.0, 4 * n)
    topology = topology_buffers(device, cell.variant, pl.dim)

    force_entry = ENTRIES[cell.variant]
    force_groups = force_grid(device, pl, scatter)
    integrate_grid = device.grid(-(-n // pl.integrate_group))
    # (entry, local size, grid, source, destination) of each launch of the frame
    launches = []
    for src, dst in pingpong(pl.substeps):
        if scatter or not pl.fused:
            launches.append((force_entry, pl.local_size, force_groups, src, None))
            launches.append(("KERNEL_INTEGRATE", pl.integrate_group, integrate_grid, src, dst))
        else:
            launches.append((force_entry, pl.local_size, force_groups, src, dst))

    def buffers_of(src: int, dst: int | None) -> dict[int, object]:
        out = {FIXED["B_X_IN"]: state[("x", src)], FIXED["B_V_IN"]: state[("v", src)], FIXED["B_F"]: forces}
        if dst is not None:
            out.update({FIXED["B_X_OUT"]: state[("x", dst)], FIXED["B_V_OUT"]: state[("v", dst)]})
        for point, buffer in zip((FIXED["B_TOPO0"], FIXED["B_TOPO1"]), topology):
            out[point] = buffer
        return out

    if pl.replay:
        points_of = lambda src, dst: {  # noqa: E731
            "B_X_IN": REPLAY_POINTS["x"][src], "B_V_IN": REPLAY_POINTS["v"][src],
            "B_X_OUT": REPLAY_POINTS["x"][dst if dst is not None else 0],
            "B_V_OUT": REPLAY_POINTS["v"][dst if dst is not None else 0],
            "B_F": REPLAY_POINTS["f"], "B_TOPO0": REPLAY_POINTS["topo"][0], "B_TOPO1": REPLAY_POINTS["topo"][1]}
        prepared = [(program(entry, points_of(src, dst), local), grid) for entry, local, grid, src, dst in launches]
        every = {REPLAY_POINTS["x"][k]: state[("x", k)] for k in (-1, 0, 1)}
        every.update({REPLAY_POINTS["v"][k]: state[("v", k)] for k in (-1, 0, 1)})
        every[REPLAY_POINTS["f"]] = forces
        every.update(dict(zip(REPLAY_POINTS["topo"], topology)))
        ctx = device.ctx

        def run() -> None:
            device.make_current()
            for point, buffer in every.items():
                buffer.bind_to_storage_buffer(point)
            for prog, grid in prepared:
                prog.shader.run(*grid)
                ctx.memory_barrier()
            device.check_error(f"the frame's {len(prepared)} dispatches")
    else:
        programs = {(entry, local): program(entry, FIXED, local) for entry, local, _, _, _ in launches}
        prepared = [(programs[(entry, local)], grid, buffers_of(src, dst)) for entry, local, grid, src, dst in launches]

        def run() -> None:
            for prog, grid, buffers in prepared:
                for point, buffer in buffers.items():
                    buffer.bind_to_storage_buffer(point)
                prog.run_groups(*grid)
                device.barrier()

    out_x, out_v = state[("x", final(pl.substeps))], state[("v", final(pl.substeps))]
    positions = np.empty(4 * n, np.float32)

    def end_to_end() -> None:
        run()
        device.download(out_x, (4 * n,), np.float32, out=positions)  # the frame's read-back

    def carry() -> None:
        device.make_current()
        device.barrier()
        device.ctx.copy_buffer(state[("x", -1)], out_x)
        device.ctx.copy_buffer(state[("v", -1)], out_v)

    first = prepared[0][0]
    report = device.kernel_report(first)
    local = pl.group[0] * pl.group[1] if pl.stencil else pl.local_size
    return Launch(
        run=run,
        outputs=lambda: {"x": from_layout(device.download(out_x, (4 * n,), np.float32), n, pl.soa),
                         "v": from_layout(device.download(out_v, (4 * n,), np.float32), n, pl.soa)},
        end_to_end=end_to_end,
        own_traffic=own_traffic(pl),
        occupancy=occupancy.describe(info, local, None, shared,
                                     **{k: v for k, v in report.items() if k != "shared_bytes"}),
        launch_shape={**pl.launch_shape(), "dispatch": list(force_groups),
                      "replay": ("programs with their bindings compiled in, buffers bound once a frame, then "
                                 "glUseProgram + glDispatchCompute + glMemoryBarrier" if pl.replay else False),
                      **({"atomics": ["", "GL_NV_shader_atomic_float", "GL_EXT_shader_atomic_float"][atomics]}
                         if scatter else {})},
    ), carry


def force_grid(device, pl, scatter: bool) -> tuple[int, int]:
    """The force pass's dispatch: 2-D groups over the grid for the stencils, the 1-D groups of
    the springs (scatter) or particles (gather-csr) folded into a 2-D grid."""
    if pl.stencil:
        return pl.grid_2d()
    items = pl.springs if scatter else pl.n
    return device.grid(-(-items // pl.local_size))


def topology_buffers(device, variant: str, dim: int) -> tuple:
    """scatter: the spring list (uvec2) and rest lengths; gather-csr: row offsets and edges
    (neighbour, rest length's bits); the stencils none (a dummy pair keeps the bindings whole)."""
    if variant == "scatter-atomic":
        pairs, kinds = model.springs(dim)
        arrays = (pairs.astype(np.uint32), model.rest_lengths(kinds))
    elif variant == "gather-csr":
        rows, cols, kinds = model.csr(dim)
        arrays = (rows, np.ascontiguousarray(np.stack([cols, model.rest_lengths(kinds).view(np.uint32)], 1)))
    else:
        arrays = (np.zeros(1, np.uint32), np.zeros(1, np.uint32))
    return tuple(device.input_buffer(a, "copy").arg for a in arrays)


# xpbd: binding points of its kernels (launch=each), and one per buffer (replay: the initial
# state, both halves of the pair, the coloured springs and their rest lengths)
XPBD_FIXED = {"B_X_IN": 0, "B_V_IN": 1, "B_P": 2, "B_V_OUT": 3, "B_TOPO0": 4, "B_TOPO1": 5}
XPBD_REPLAY = {"x": {-1: 0, 0: 2, 1: 4}, "v": {-1: 1, 0: 3, 1: 5}, "topo": (6, 7)}


def prepare_xpbd(cell: Cell, device, inputs: dict, pl) -> tuple[Launch, Callable[[], None]]:
    """xpbd: per substep the predict (into the destination positions), one dispatch per colour
    (its spring range compiled in: COLOUR_BEGIN, COLOUR_COUNT), the velocity pass; a memory barrier
    after each. launch=replay as for the other variants: a program per (kernel, colour, pair half)
    with its binding points compiled in, every buffer bound once a frame."""
    info = device.info
    check_launch(pl, info.max_work_group_size, info.max_work_item_sizes, info.local_mem_bytes,
                 "GL_MAX_COMPUTE_WORK_GROUP_INVOCATIONS")
    if pl.replay:
        bindings = int(device.ctx.info.get(GL_MAX_SHADER_STORAGE_BUFFER_BINDINGS, 0) or 0)
        if bindings < 8:
            raise Skip(f"replay binds the frame's 8 buffers at once; {info.name} has {bindings} storage-buffer "
                       "binding points")
    n = pl.n
    for name in ("x", "v"):
        device.check_storage(16 * n, f"the {name} state")
    base = {**defines(pl), "FUSED": 0, "CLEAR_FORCES": 0, "FLOAT_ATOMICS": 0, "KERNEL_XPBD": 1}
    state = {("x", -1): device.input_buffer(to_layout(inputs["x"], pl.soa), "copy").arg,
             ("v", -1): device.input_buffer(to_layout(inputs["v"], pl.soa), "copy").arg}
    for half in (0, 1):
        for name in ("x", "v"):
            state[(name, half)] = device.empty((4 * n,), np.float32)
            device.fill_uint(state[(name, half)], 0xFFFFFFFF, 4 * n)  # poisoned: NaN
    pairs, kinds, offsets = model.colouring(pl.dim)
    topology = tuple(device.input_buffer(a, "copy").arg
                     for a in (pairs.astype(np.uint32), model.rest_lengths(kinds)))
    particle_grid = device.grid(-(-n // pl.local_size))
    colours = [(int(b), int(e - b)) for b, e in zip(offsets[:-1], offsets[1:])]
    # (entry, extra defines, grid, source, destination) of each dispatch of the frame
    launches = []
    for src, dst in pingpong(pl.substeps):
        launches.append(("KERNEL_XPBD_PREDICT", {}, particle_grid, src, dst))
        for begin, count in colours:
            launches.append(("KERNEL_XPBD_COLOUR", {"COLOUR_BEGIN": begin, "COLOUR_COUNT": count},
                             device.grid(-(-count // pl.local_size)), src, dst))
        launches.append(("KERNEL_XPBD_VELOCITY", {}, particle_grid, src, dst))

    def program(entry: str, extra: dict, points: dict):
        return device.build(KERNEL_FILE, {**base, entry: 1, **extra, **points}, 0)

    if pl.replay:
        def points_of(src: int, dst: int) -> dict:
            return {"B_X_IN": XPBD_REPLAY["x"][src], "B_V_IN": XPBD_REPLAY["v"][src], "B_P": XPBD_REPLAY["x"][dst],
                    "B_V_OUT": XPBD_REPLAY["v"][dst], "B_TOPO0": XPBD_REPLAY["topo"][0],
                    "B_TOPO1": XPBD_REPLAY["topo"][1]}
        prepared = [(program(entry, extra, points_of(src, dst)), grid) for entry, extra, grid, src, dst in launches]
        every = {XPBD_REPLAY[name][k]: state[(name, k)] for name in ("x", "v") for k in (-1, 0, 1)}
        every.update(dict(zip(XPBD_REPLAY["topo"], topology)))
        ctx = device.ctx

        def run() -> None:
            device.make_current()
            for point, buffer in every.items():
                buffer.bind_to_storage_buffer(point)
            for prog, grid in prepared:
                prog.shader.run(*grid)
                ctx.memory_barrier()
            device.check_error(f"the frame's {len(prepared)} dispatches")
    else:
        def buffers_of(src: int, dst: int) -> dict:
            return {XPBD_FIXED["B_X_IN"]: state[("x", src)], XPBD_FIXED["B_V_IN"]: state[("v", src)],
                    XPBD_FIXED["B_P"]: state[("x", dst)], XPBD_FIXED["B_V_OUT"]: state[("v", dst)],
                    XPBD_FIXED["B_TOPO0"]: topology[0], XPBD_FIXED["B_TOPO1"]: topology[1]}
        prepared = [(program(entry, extra, XPBD_FIXED), grid, buffers_of(src, dst))
                    for entry, extra, grid, src, dst in launches]

        def run() -> None:
            for prog, grid, buffers in prepared:
                for point, buffer in buffers.items():
                    buffer.bind_to_storage_buffer(point)
                prog.run_groups(*grid)
                device.barrier()

    out_x, out_v = state[("x", final(pl.substeps))], state[("v", final(pl.substeps))]
    positions = np.empty(4 * n, np.float32)

    def end_to_end() -> None:
        run()
        device.download(out_x, (4 * n,), np.float32, out=positions)  # the frame's read-back

    def carry() -> None:
        device.make_current()
        device.barrier()
        device.ctx.copy_buffer(state[("x", -1)], out_x)
        device.ctx.copy_buffer(state[("v", -1)], out_v)

    report = device.kernel_report(prepared[1][0])  # a colour's
    return Launch(
        run=run,
        outputs=lambda: {"x": from_layout(device.download(out_x, (4 * n,), np.float32), n, pl.soa),
                         "v": from_layout(device.download(out_v, (4 * n,), np.float32), n, pl.soa)},
        end_to_end=end_to_end,
        own_traffic=own_traffic(pl),
        occupancy=occupancy.describe(info, pl.local_size, None, 0,
                                     **{k: v for k, v in report.items() if k != "shared_bytes"}),
        launch_shape={**pl.launch_shape(), "dispatch": list(particle_grid),
                      "replay": ("programs with their bindings compiled in, buffers bound once a frame, then "
                                 "glUseProgram + glDispatchCompute + glMemoryBarrier" if pl.replay else False)},
    ), carry


IMPLEMENTATIONS = {name: setup for name in (*ENTRIES, "xpbd")}
