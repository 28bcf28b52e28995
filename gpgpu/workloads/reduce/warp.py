"""reduce in NVIDIA Warp (kernels/reduce/reduce_warp.py), the same geometry as reduce.cl.

Warp runs a CPU kernel on one thread, so launch axes mean nothing on warp:cpu: the harness runs
only the first local_size of a sweep there (DeviceInfo.ignored_axes) and skips the others with that
reason; the local_size still decides how many partials pass 1 writes. Warp and its kernels are imported inside
setup, so listing this module's variants works without Warp installed.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from gpgpu.backends import kernelsrc, occupancy
from gpgpu.errors import Skip
from gpgpu.workloads.common import require_local_size
from gpgpu.workloads.reduce import local_extra_words, require_local_memory
from gpgpu.workloads.reduce.geometry import Plan, plan, require_compensable, require_vector_width
from gpgpu.workloads.reduce.host import end_to_end, kernel_launch
from gpgpu.workloads.spec import Cell, Launch, Traffic

WARP_SIZE = 32
CPU_TILE_STORAGE = 256 * 1024  # WP_MAX_CPU_SHARED (warp/native/tile.h): a CPU kernel's shared tiles


def setup(cell: Cell, device, inputs: dict) -> Launch:
    """Pass 1 of the variant (plus pass 2 for two-pass plans), enqueue-only `run`."""
    kernels = kernelsrc.warp_module("reduce/reduce_warp.py")

    p, info = cell.p, device.info
    _check_device(cell, device)
    # wider wp.types.vector loads are expressible but not written yet: an honest skip
    require_vector_width(cell, (4,), "the Warp kernel is written for wp.vec4 loads only")
    require_compensable(cell)
    pl = plan(cell)
    if cell.variant == "tree-local" and p["op"] in ("min", "max") and p["n"] < pl.local_size:
        raise Skip(f"tree-local min/max needs n >= local_size (n={p['n']}, local_size={pl.local_size})")
    block_dim = device.effective_block_dim(pl.local_size)
    shared = _shared_bytes(cell, pl, block_dim)
    if cell.variant == "tree-local":  # the tiles plus the local_extra pad, against the device
        limit = info.local_mem_bytes if info.kind != "cpu" else CPU_TILE_STORAGE
        shared = require_local_memory(cell, shared, limit, "Warp's shared memory per block" if info.kind != "cpu"
                                      else "Warp's CPU tile storage")
    x, y = _inputs(device, inputs, p["host_memory"])
    out = device.empty(1, np.float32)
    if cell.variant == "compensated":
        import warp as wp

        partials = device.wp.empty(max(pl.partials, 1), dtype=wp.vec2, device=device.dev)
        partials.fill_(wp.vec2(float("nan"), float("nan")))
    else:
        partials = device.empty(max(pl.partials, 1), np.float32)
        device.fill(partials, np.nan, max(pl.partials, 1))
    device.fill(out, np.nan, 1)  # poisoned: a kernel that writes nothing fails

    commands = [_pass1(cell, device, kernels, pl, x, y, out, partials)]
    if cell.variant == "compensated":
        commands += _fold_pairs(device, kernels, partials, out, pl.partials)
    elif pl.partials:
        commands.append(device.launch(kernels.partials_kernel(p["op"]), [1],
                                      [partials, out, pl.partials, pl.local_size],
                                      block_dim=pl.local_size, tiled=True))

    def run() -> None:
        for command in commands:
            command.launch()

    return kernel_launch(device, cell, pl, x, y, out, run,
                         occupancy.describe(info, pl.local_size, None, shared,
                                            block_dim=block_dim, shared_bytes_source="estimate"),
                         block_dim=block_dim, serial_chain=_serial_chain(cell, pl, block_dim))


def setup_library(cell: Cell, device, inputs: dict) -> Launch:
    """wp.utils.array_sum / array_inner (CUB on CUDA, a serial loop on the CPU)."""
    p = cell.p
    if p["op"] in ("min", "max"):
        raise Skip("Warp's utils have no min/max reduction")
    import warp as wp

    x, y = _inputs(device, inputs, p["host_memory"])
    out = device.empty(1, np.float32)
    device.fill(out, np.nan, 1)
    if p["op"] == "dot":
        run = lambda: wp.utils.array_inner(x.arg, y.arg, out=out)  # noqa: E731
    else:
        run = lambda: wp.utils.array_sum(x.arg, out=out)  # noqa: E731
    vectors = 2 if p["op"] == "dot" else 1
    return Launch(
        run=run,
        outputs=lambda: {"result": device.download(out, (1,), np.float32)},
        end_to_end=end_to_end(device, x, y, out, None, run),
        own_traffic=Traffic(4 * p["n"] * vectors, 4),
        # The library's order is its own (serial on the CPU): bound it by a full-length chain.
        check_context={"serial_chain": p["n"]},
    )


def _check_device(cell: Cell, device) -> None:
    p, info = cell.p, device.info
    if info.kind != "cpu":
        require_local_size(p.get("local_size", 1), info.max_work_group_size, "Warp's CUDA block limit")


def _inputs(device, inputs: dict, strategy: str):
    x = device.input_buffer(inputs["x"], strategy)
    y = device.input_buffer(inputs["y"], strategy) if "y" in inputs else x
    return x, y


def _pass1(cell: Cell, device, kernels, pl: Plan, x, y, out, partials) -> Any:
    """Record the first launch of the variant; the kernels' argument lists follow reduce.cl."""
    p, variant, ls = cell.p, cell.variant, pl.local_size
    n, op = p["n"], p["op"]
    contiguous = int(p.get("access") == "contiguous")
    target = partials if pl.partials else out
    if variant == "atomic":
        return device.launch(kernels.atomic_kernel(op), pl.global_size, [x.arg, y.arg, out, n],
                             block_dim=ls)
    if variant == "tree-local":
        return device.launch(kernels.tree_kernel(op, ls, local_extra_words(cell)), [pl.groups],
                             [x.arg, y.arg, partials, n],
                             block_dim=ls, tiled=True)
    if variant == "coarsened":
        args = [x.arg, y.arg, target, n, ls, pl.global_size, pl.items_per_thread, contiguous,
                int(pl.partials == 0)]
        return device.launch(kernels.coarse_kernel(op), [pl.groups], args, block_dim=ls, tiled=True)
    if variant == "vec4":
        x4, y4 = _vec4_views(device, x, y, n)
        args = [x4, y4, partials, n // 4, ls, pl.global_size, pl.items_per_thread, contiguous, x.arg, y.arg, n]
        return device.launch(kernels.vec4_kernel(op), [pl.groups], args, block_dim=ls, tiled=True)
    if variant == "subgroup":
        args = [x.arg, y.arg, partials, n, ls, pl.global_size, pl.items_per_thread]
        return device.launch(kernels.subgroup_kernel(op), [pl.groups], args, block_dim=ls, tiled=True)
    if variant == "compensated":  # plain SIMT: one (sum, error) pair per work-item
        args = [x.arg, partials, n, pl.global_size, pl.items_per_thread, contiguous]
        return device.launch(kernels.reduce_compensated, pl.global_size, args, block_dim=ls)
    if variant == "private":  # plain SIMT: no group combine, one partial per work-item
        x4, y4 = _vec4_views(device, x, y, n)
        args = [x4, y4, partials, n // 4, pl.global_size, pl.items_per_thread, contiguous, x.arg, y.arg, n]
        return device.launch(kernels.private_kernel(op), pl.global_size, args, block_dim=ls)
    raise Skip(f"reduce/{variant} is not written for warp")


def _vec4_views(device, x, y, n: int) -> tuple[Any, Any]:
    """The whole vec4s of the float32 inputs (n // 4 of them, at least one so the array is not
    empty), without a copy; the kernels add the last n % 4 floats from the float arrays."""
    import warp as wp

    whole = max(4 * (n // 4), 4) if n >= 4 else None

    def view(a):
        return device.view(a[:whole], wp.vec4) if whole else device.view(device.empty(4, np.float32), wp.vec4)

    x4 = view(x.arg)
    return x4, (view(y.arg) if y is not x else x4)


def _group_chain(local_size: int, block_dim: int) -> int:
    """Dependent combines of one group's reduction: on CUDA a shuffle tree per warp, then
    thread 0 folds the warps' values; with block_dim 1 (CPU) one thread folds every
    work-item's value (or, for the tree, every tile element) in turn."""
    if block_dim == 1:
        return local_size
    width = min(block_dim, WARP_SIZE)
    return math.ceil(math.log2(width)) + math.ceil(block_dim / WARP_SIZE) - 1


def _fold_pairs(device, kernels, pairs, out, m: int) -> list:
    """Pass 2 of the compensated sum: the (sum, error) pairs halved in place, level by level."""
    commands = []
    while m > 1:
        half = (m + 1) // 2
        commands.append(device.launch(kernels.fold_compensated_pairs, m - half, [pairs, m, half], block_dim=256))
        m = half
    commands.append(device.launch(kernels.finish_compensated, 1, [pairs, out], block_dim=256))
    return commands


def _serial_chain(cell: Cell, pl: Plan, block_dim: int) -> int:
    """The plan's chain plus what Warp's group reductions add (the sum tolerance uses it)."""
    if cell.variant == "atomic":
        return pl.serial_chain
    if cell.variant == "compensated":  # pass 2 halves the pairs log2(partials) times
        return pl.items_per_thread + math.ceil(math.log2(max(pl.partials, 2))) + 1
    # group reductions: pass 1 (not for private: one partial per work-item) and pass 2
    passes = int(cell.variant != "private") + int(pl.partials > 0)
    chain = pl.serial_chain + passes * _group_chain(pl.local_size, block_dim)
    if block_dim == 1 and pl.partials:
        chain += pl.partials  # pass 2 on one thread folds every partial into one value
    return chain


def _shared_bytes(cell: Cell, pl: Plan, block_dim: int) -> int:
    """Estimate (Warp reports no per-kernel resources): one float per warp for the block
    reduction, its counter and the extracted result; tree-local adds its staged tiles."""
    reduction = 4 * math.ceil(block_dim / WARP_SIZE) + 8 if block_dim > WARP_SIZE else 4
    if cell.variant == "tree-local":
        tiles = 4 if cell.p["op"] == "dot" else 2
        return reduction + tiles * 4 * pl.local_size
    return 0 if cell.variant in ("atomic", "private") else reduction


IMPLEMENTATIONS = {"atomic": setup, "tree-local": setup, "coarsened": setup, "vec4": setup,
                   "subgroup": setup, "private": setup, "compensated": setup, "library": setup_library}
UNSUPPORTED: dict[str, str] = {}
