"""cloth in OpenCL C (kernels/cloth/cloth.cl), on the launch geometry every language shares.

launch=each: every substep's kernels enqueued through pyopencl's Kernel.__call__, which sets every
argument (clSetKernelArg) and then enqueues (clEnqueueNDRangeKernel), as a host loop over substeps
does. launch=replay: the frame's launches prepared once at setup, one kernel object per
(kernel, ping-pong buffers) with its arguments set there, so a frame is the bare list of
clEnqueueNDRangeKernel calls. That is all OpenCL 1.2-3.0 core offers: it removes the argument
setting, not the per-launch enqueue. Recording the frame into a command buffer
(cl_khr_command_buffer, OpenCL 3.0) would remove that too; pyopencl has no binding for it, so it is
not used even where a device lists the extension (launch_shape says whether this one does).

xpbd: 18 launches a substep (predict, 16 colours, velocity; 288 a frame), each colour's spring range
passed as two int arguments; on PoCL the frame is launch-bound (replay, which only drops the
argument setting, saves about a third of it at 128^2).

Float atomics for scatter-atomic: cl_ext_float_atomics where the device has it, NVIDIA's
red.global.add.f32 through inline PTX on NVIDIA (its OpenCL has no float-atomic extension), else a
compare-and-swap loop over the float's bits (OpenCL 1.2). On PoCL the square root is
__builtin_sqrtf (LLVM's correctly rounded sqrt intrinsic, which its vectoriser widens; PoCL's own
sqrt is a library call that stops the vectorisation of the whole kernel); elsewhere the OpenCL sqrt.
"""

from __future__ import annotations

from typing import Callable

import numpy as np

from gpgpu.backends import occupancy
from gpgpu.workloads.cloth import gravity_of, model
from gpgpu.workloads.cloth.geometry import (
    Plan,
    check_launch,
    defines,
    final,
    from_layout,
    own_traffic,
    pingpong,
    plan,
    to_layout,
)
from gpgpu.workloads.spec import Cell, Launch

KERNEL_FILE = "cloth/cloth.cl"
ATOMIC_MODES = {0: "compare-and-swap on the float's bits", 1: "cl_ext_float_atomics atomic_fetch_add",
                2: "NVIDIA PTX red.global.add.f32"}


def atomic_mode(device) -> int:
    if device.info.features.get("float_atomics"):
        return 1
    return 2 if device.is_nvidia else 0


def setup(cell: Cell, device, inputs: dict) -> Launch:
    return prepare(cell, device, inputs)[0]


def prepare(cell: Cell, device, inputs: dict) -> tuple[Launch, Callable[[], None]]:
    """The cell's Launch, and `carry`: copies the state after a frame into the initial buffers, so
    the next frame goes on from it (what a simulation steps with)."""
    info, cl, q = device.info, device.cl, device.queue
    pl = plan(cell, gravity_of(inputs))
    shared = check_launch(pl, info.max_work_group_size, info.max_work_item_sizes, info.local_mem_bytes,
                          "the device's max work-group size")
    scatter = cell.variant == "scatter-atomic"
    mode = atomic_mode(device) if scatter else 0
    pocl = "portable computing language" in device.platform.name.lower()
    built = device.build(KERNEL_FILE, {**defines(pl), "ATOMIC_MODE": mode, "CLEAR_FORCES": int(scatter),
                                       "FUSED": int(pl.fused), "SQRT_BUILTIN": int(pocl)})
    n = pl.n
    state_in = (upload(device, to_layout(inputs["x"], pl.soa)), upload(device, to_layout(inputs["v"], pl.soa)))
    pairs = [(device.empty((n, 4), np.float32), device.empty((n, 4), np.float32)) for _ in range(2)]
    for buffer in (b for pair in pairs for b in pair):
        device.fill(buffer, np.nan, 4 * n)  # poisoned: a particle nobody writes fails the check
    forces = device.empty((n, 4), np.float32)
    device.fill(forces, 0.0, 4 * n)  # scatter's accumulator starts cleared; integrate clears it after
    topology = topology_buffers(device, cell.variant, pl.dim)

    launches = frame_launches(pl, cell.variant, state_in, pairs, forces, topology)
    names = sorted({name for name, _, _, _ in launches})
    kernels = {name: built.kernel(name) for name in names}
    if pl.replay:
        prepared = []
        for name, gsize, lsize, args in launches:
            kernel = cl.Kernel(built.program, name)  # one object per argument set: set once, here
            kernel.set_args(*args)
            prepared.append((kernel, gsize, lsize, args))  # clSetKernelArg keeps no reference: the list does

        def run():
            events = [cl.enqueue_nd_range_kernel(q, k, g, ls) for k, g, ls, _ in prepared]
            return [events[0], events[-1]]
    else:
        def run():
            events = [kernels[name](q, g, ls, *args) for name, g, ls, args in launches]
            return [events[0], events[-1]]

    out_x, out_v = pairs[final(pl.substeps)]
    positions = np.empty(4 * n, np.float32)

    def end_to_end() -> None:
        run()
        device.download(out_x, (4 * n,), np.float32, out=positions)  # the frame's read-back

    first = names[0] if scatter else next(k for k in names if k != "integrate")
    report = device.kernel_report(built, first)
    local = pl.group[0] * pl.group[1] if pl.stencil else pl.local_size
    reported = {k: v for k, v in report.items() if k not in ("registers", "local_mem_bytes")}

    def carry() -> None:
        cl.enqueue_copy(q, state_in[0], out_x)
        cl.enqueue_copy(q, state_in[1], out_v)

    return Launch(
        run=run,
        outputs=lambda: {"x": from_layout(device.download(out_x, (4 * n,), np.float32), n, pl.soa),
                         "v": from_layout(device.download(out_v, (4 * n,), np.float32), n, pl.soa)},
        end_to_end=end_to_end,
        own_traffic=own_traffic(pl),
        occupancy=occupancy.describe(info, local, report.get("registers"), shared, **reported),
        launch_shape={**pl.launch_shape(), "kernels": names,
                      "replay": ("kernels with arguments set once, enqueued in a prepared list"
                                 if pl.replay else False),
                      "cl_khr_command_buffer": "cl_khr_command_buffer" in info.extensions,
                      "sqrt": "__builtin_sqrtf" if pocl else "sqrt",
                      **({"atomics": ATOMIC_MODES[mode]} if scatter else {})},
    ), carry


def upload(device, host: np.ndarray):
    buffer = device.empty(host.shape, host.dtype)
    device.cl.enqueue_copy(device.queue, buffer, host, is_blocking=True)
    return buffer


def topology_buffers(device, variant: str, dim: int) -> tuple:
    """scatter: the spring list (uint2) and rest lengths; gather-csr: row offsets and edges
    (neighbour, rest length's bits); the stencils need none."""
    if variant == "scatter-atomic":
        pairs, kinds = model.springs(dim)
        return upload(device, pairs.astype(np.uint32)), upload(device, model.rest_lengths(kinds))
    if variant == "gather-csr":
        rows, cols, kinds = model.csr(dim)
        edges = np.stack([cols, model.rest_lengths(kinds).view(np.uint32)], 1)
        return upload(device, rows), upload(device, np.ascontiguousarray(edges))
    if variant == "xpbd":
        pairs, kinds, _ = model.colouring(dim)
        return upload(device, pairs.astype(np.uint32)), upload(device, model.rest_lengths(kinds))
    return ()


def round_up(count: int, group: int) -> int:
    return -(-count // group) * group


def frame_launches(pl: Plan, variant: str, state_in, pairs, forces, topology) -> list:
    """(kernel, global size, local size, arguments) of every launch of the frame, in order. xpbd:
    the predict writes the destination positions, the colours update them in place (their spring
    range as two int arguments), the velocity pass writes the destination velocities."""
    out = []
    one_d = ((round_up(pl.n, pl.integrate_group),), (pl.integrate_group,))
    for src, dst in pingpong(pl.substeps):
        xs, vs = state_in if src < 0 else pairs[src]
        xd, vd = pairs[dst]
        if variant == "xpbd":
            offsets = model.colouring(pl.dim)[2]
            out.append(("xpbd_predict", *one_d, (xs, vs, xd)))
            for begin, end in zip(offsets[:-1], offsets[1:]):
                out.append(("xpbd_colour", (round_up(int(end - begin), pl.local_size),), (pl.local_size,),
                            (xd, *topology, np.int32(begin), np.int32(end - begin))))
            out.append(("xpbd_velocity", *one_d, (xs, vs, xd, vd)))
            continue
        if variant == "scatter-atomic":
            out.append(("springs_scatter", (round_up(pl.springs, pl.local_size),), (pl.local_size,),
                        (xs, vs, *topology, forces)))
            out.append(("integrate", *one_d, (xs, vs, forces, xd, vd)))
            continue
        tail = (xd, vd) if pl.fused else (forces,)
        if variant == "gather-csr":
            out.append(("gather_csr", (round_up(pl.n, pl.local_size),), (pl.local_size,), (xs, vs, *topology, *tail)))
        else:
            gx, gy = pl.group
            grid = pl.grid_2d()
            name = "stencil" if variant == "stencil" else "stencil_local"
            out.append((name, (grid[0] * gx, grid[1] * gy), (gx, gy), (xs, vs, *tail)))
        if not pl.fused:
            out.append(("integrate", *one_d, (xs, vs, forces, xd, vd)))
    return out


IMPLEMENTATIONS = {name: setup for name in ("scatter-atomic", "gather-csr", "stencil", "stencil-local", "xpbd")}
