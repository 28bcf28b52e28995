"""memspace in NVIDIA Warp (kernels/memspace/memspace_warp.py), the geometry of memspace.cl.

Warp runs a CPU kernel on one thread, so local_size and group mean nothing on warp:cpu (the
harness runs their first value only); local_size still sets the global size, hence which
positions each work-item owns, so the sums are those of every other language. Warp and its
kernels are imported inside setup, so listing this module's variants works without Warp.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from gpgpu.backends import kernelsrc, occupancy
from gpgpu.workloads.common import require_local_size
from gpgpu.workloads.memspace import geometry
from gpgpu.workloads.memspace.geometry import TABLE_SIZE, TILE, plan
from gpgpu.workloads.spec import Cell, Launch

KERNEL_FILE = "memspace/memspace_warp.py"


def setup(cell: Cell, device, inputs: dict) -> Launch:
    """Upload, poison and record the launch (nothing here is timed)."""
    kernels = kernelsrc.warp_module(KERNEL_FILE)
    if cell.variant in ("image-2d", "buffer-2d"):
        return _setup_2d(cell, device, kernels, inputs)
    info, pl = device.info, plan(cell)
    geometry.require_vector_width(cell, (1, 4), "the Warp kernels load float32 or wp.vec4")
    if info.kind != "cpu":
        require_local_size(pl.local_size, info.max_work_group_size, "Warp's CUDA block limit")
    count = geometry.outputs(cell)
    sums = _poisoned(device, count)
    command, shape = _command(cell, device, kernels, inputs, pl, sums)
    block_dim = device.effective_block_dim(pl.local_size)
    shared = 4 * TILE if cell.variant == "local-banks" else 0
    return Launch(
        run=command.launch,  # the recorded launch keeps its argument arrays (fwd_args)
        outputs=lambda: {"sums": device.download(sums, (count,), np.float32)},
        own_traffic=geometry.own_traffic(cell),
        occupancy=occupancy.describe(info, pl.local_size, None, shared, block_dim=block_dim,
                                     **({"shared_bytes_source": "tile shape"} if shared else {})),
        launch_shape=geometry.launch_shape(cell, **pl.launch_shape(), block_dim=block_dim, **shape),
    )


def _command(cell: Cell, device, kernels, inputs: dict, pl: geometry.Plan, sums) -> tuple[Any, dict]:
    """The recorded launch of the variant, and what its launch shape adds."""
    p, ls, grid = cell.p, pl.local_size, pl.global_size
    n, items = p["n"], pl.items
    contiguous = int(p.get("walk") == "contiguous")
    if cell.variant in geometry.WALK_VARIANTS:
        x = device.input_buffer(inputs["x"], "copy").arg
        if cell.variant == "global-coalesced" and p["vector_width"] == 4:
            args = [_vec4_view(device, x, n), x, sums, n, items, grid, contiguous]
            return device.launch(kernels.read_coalesced_vec4, grid, args, block_dim=ls), {}
        if cell.variant == "global-coalesced":
            args = [x, sums, n, items, grid, contiguous]
            return device.launch(kernels.read_coalesced, grid, args, block_dim=ls), {}
        if cell.variant == "global-strided":
            args = [x, sums, n, pl.rows, p["stride"], items, grid, contiguous]
            return device.launch(kernels.read_strided, grid, args, block_dim=ls), {}
        perm = device.input_buffer(inputs["perm"], "copy").arg
        return device.launch(kernels.read_random, grid, [x, perm, sums, n, items, grid, contiguous], block_dim=ls), {}
    if cell.variant == "local-banks":
        table = device.input_buffer(inputs["table"], "copy").arg
        args = [table, sums, n, items, ls, p["bank_stride"]]
        return (device.launch(kernels.read_local_banks, [pl.groups], args, block_dim=ls, tiled=True),
                {"tile": "wp.tile_load(storage='shared'), read by wp.tile_extract at each thread's index"})
    values = inputs["table"][:TABLE_SIZE]
    if cell.variant == "private-array":
        table = device.input_buffer(values, "copy").arg
        kernel = kernels.private_kernel(p["array_size"])
        return (device.launch(kernel, grid, [table, sums, n, items], block_dim=ls),
                {"array": f"wp.types.vector(length={p['array_size']}) local, dynamically indexed"})
    divergent = int(cell.variant == "table-divergent")
    if p["table"] == "constant":
        table = kernels.TableVector(*[float(v) for v in values])
        return (device.launch(kernels.read_table_parameter, grid, [table, sums, n, items, divergent], block_dim=ls),
                {"table_space": "by-value kernel parameter (Warp has no __constant space)"})
    table = device.input_buffer(values, "copy").arg
    return (device.launch(kernels.read_table_global, grid, [table, sums, n, items, divergent], block_dim=ls),
            {"table_space": "global array"})


def _vec4_view(device, x, n: int) -> Any:
    """The whole vec4s of x without a copy (a 4-float stand-in when there is none: the kernel
    reads no vector then)."""
    wp = device.wp
    whole = 4 * (n // 4)
    return device.view(x[:whole] if whole else device.empty(4, np.float32), wp.vec4)


def _poisoned(device, count: int) -> Any:
    sums = device.empty(count, np.float32)
    device.fill(sums, np.nan)  # a sum the kernel does not write fails the check
    return sums


def _setup_2d(cell: Cell, device, kernels, inputs: dict) -> Launch:
    info, im = device.info, geometry.image(cell)
    gx, gy = geometry.group_2d(cell, None if info.kind == "cpu" else info.max_work_group_size, None)
    pixels = geometry.padded_image(inputs["x"], im)
    if cell.variant == "image-2d":
        wp = device.wp
        source = wp.Texture2D(pixels, filter_mode=wp.TextureFilterMode.CLOSEST,
                              address_mode=wp.TextureAddressMode.CLAMP, normalized_coords=False, device=device.dev)
        kernel = kernels.read_image_2d
    else:
        source, kernel = device.input_buffer(pixels, "copy").arg, kernels.read_buffer_2d
    count = geometry.outputs(cell)
    sums = _poisoned(device, count)
    block_dim = device.effective_block_dim(gx * gy)
    command = device.launch(kernel, [im.row_blocks, im.width], [source, sums, im.width, im.rows, im.items],
                            block_dim=gx * gy)
    return Launch(
        run=command.launch,
        outputs=lambda: {"sums": device.download(sums, (count,), np.float32)},
        own_traffic=geometry.own_traffic(cell),
        occupancy=occupancy.describe(info, gx * gy, None, 0, block_dim=block_dim),
        launch_shape={"dim": [im.row_blocks, im.width], "block_dim": block_dim, "image": [im.width, im.rows],
                      "items_per_thread": im.items,
                      "block": "gx*gy consecutive threads of a row (Warp flattens 2-D launches)",
                      **({"texture": "Texture2D r32f, CLOSEST"} if cell.variant == "image-2d" else {})},
    )


IMPLEMENTATIONS = {name: setup for name in ("global-coalesced", "global-strided", "global-random", "local-banks",
                                            "table-broadcast", "table-divergent", "private-array", "image-2d",
                                            "buffer-2d")}
UNSUPPORTED: dict[str, str] = {}
