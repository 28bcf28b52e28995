"""gemm in NVIDIA Warp (kernels/gemm/gemm_warp.py), on the launch geometry every language shares.

simt-naive and simt-tiled are SIMT kernels (wp.launch over outputs or register blocks); tile-api
and tile-prefetch use Warp's tile API (wp.launch_tiled), blocks of tile_threads threads. Warp runs
a CPU kernel on one thread (effective block_dim 1): there a tile block is one thread running the
tile operations alone."""

from __future__ import annotations

import math

import numpy as np

from gpgpu.backends import kernelsrc, occupancy
from gpgpu.errors import Skip
from gpgpu.workloads.common import require_local_size
from gpgpu.workloads.gemm.geometry import own_traffic, plan
from gpgpu.workloads.spec import Cell, Launch

KERNELS = "gemm/gemm_warp.py"
TILE_VARIANTS = ("tile-api", "tile-prefetch")


def check_tile_launch(pl, block_dim: int, info) -> None:
    """A tile-api block is tile_threads threads sharing the tiles, whatever the tile's size (the
    plan's work-group, tile / block outputs, is the SIMT ladder's shape, not this one's): the block
    must fit the CUDA limit and one A and one B tile the shared memory."""
    require_local_size(block_dim, info.max_work_group_size, "Warp's CUDA block limit")
    per_element = pl.element + (4 if pl.half else 0)  # half tiles also get float32 copies (tile_astype)
    tiles = per_element * (pl.tm + pl.tn) * pl.tk
    if info.local_mem_bytes and tiles > info.local_mem_bytes:
        raise Skip(f"tile={pl.tm}x{pl.tn}x{pl.tk} needs {tiles} bytes of shared memory for its A and B tiles; "
                   f"the device has {info.local_mem_bytes}")


class Layer:
    def __init__(self, cell: Cell, device, inputs: dict):
        self.device, self.pl = device, plan(cell)
        self.tile_threads = cell.p.get("tile_threads", 0)  # tile variants only
        pl, kernels = self.pl, kernelsrc.warp_module(KERNELS)
        self.x, self.w = (self.upload(inputs[name]) for name in ("x", "w"))
        self.b = self.upload(inputs["b"].reshape(1, -1))
        self.out = device.empty((pl.m, pl.n), np.float32)
        self.out.fill_(float("nan"))  # poisoned: an output nobody writes fails the check
        self.commands = [self.gemm_command(cell.variant, kernels)]
        if not pl.fused:
            epilogue = kernels.epilogue_kernel(pl.activation)
            self.commands.append(device.launch(epilogue, [pl.m, pl.n], [self.b, self.out],
                                               block_dim=device.effective_block_dim(256)))
        device.synchronize()

    def upload(self, host: np.ndarray):
        """A device copy of an input in its own dtype (float32, or float16 for half storage)."""
        array = self.device.empty(host.shape, host.dtype)
        self.device.fill(array, np.ascontiguousarray(host))
        return array

    def gemm_command(self, variant: str, kernels):
        pl, device = self.pl, self.device
        args = [self.x, self.w, self.b, self.out]
        if variant in TILE_VARIANTS:
            self.block_dim = device.effective_block_dim(self.tile_threads)
            if device.info.kind != "cpu":
                check_tile_launch(pl, self.block_dim, device.info)
            kernel = kernels.tile_kernel(pl.activation, pl.fused, pl.tm, pl.tn, pl.tk, pl.storage,
                                         prefetch=variant == "tile-prefetch")
            self.dim, self.api = [*reversed(pl.groups)], "wp.launch_tiled + tile_load / tile_matmul / tile_store"
            return device.launch(kernel, self.dim, [*args, math.ceil(pl.k / pl.tk)], block_dim=self.block_dim,
                                 tiled=True)
        self.block_dim = device.effective_block_dim(256)
        sizes = [pl.m, pl.n, pl.k]
        if variant == "simt-naive":
            kernel = kernels.naive_kernel(pl.activation, pl.fused, pl.storage)
            self.dim, self.api = [pl.m, pl.n], "wp.launch (SIMT), one output per thread"
        else:
            kernel = kernels.blocked_kernel(pl.activation, pl.fused, pl.r, pl.c, pl.storage)
            self.dim = [math.ceil(pl.m / pl.r), math.ceil(pl.n / pl.c)]
            self.api = "wp.launch (SIMT), a register block per thread"
        return device.launch(kernel, self.dim, [*args, *sizes], block_dim=self.block_dim)

    def run(self) -> None:
        for command in self.commands:
            command.launch()

    def read(self) -> np.ndarray:
        return self.device.download(self.out, (self.pl.m, self.pl.n), np.float32)


def setup(cell: Cell, device, inputs: dict) -> Launch:
    layer = Layer(cell, device, inputs)
    pl = layer.pl

    def end_to_end() -> None:
        for array, name in ((layer.x, "x"), (layer.w, "w"), (layer.b, "b")):
            device.fill(array, inputs[name].reshape(array.shape))
        layer.run()
        layer.read()

    tiled = cell.variant in TILE_VARIANTS
    shared = pl.local_bytes if tiled else 0
    shape = pl.launch_shape() if tiled else {"block": f"{pl.r}x{pl.c}"}
    return Launch(
        run=layer.run,
        outputs=lambda: {"out": layer.read()},
        end_to_end=end_to_end,
        own_traffic=own_traffic(pl),
        occupancy=occupancy.describe(device.info, layer.block_dim, None, shared, block_dim=layer.block_dim,
                                     shared_bytes_source="estimate"),
        launch_shape={**shape, "dim": layer.dim, "block_dim": layer.block_dim, "api": layer.api,
                      "epilogue": "fused" if pl.fused else "separate", "storage": pl.storage},
    )


IMPLEMENTATIONS = {"simt-naive": setup, "simt-tiled": setup, "tile-api": setup, "tile-prefetch": setup}
_LOCAL = "Warp's SIMT code has no addressable shared memory (a block shares loads only through the tile API: tile-api)"
UNSUPPORTED = {
    "tiled-local": _LOCAL,
    "blocked-1d": _LOCAL + "; simt-tiled blocks in registers",
    "blocked-2d": _LOCAL + "; simt-tiled blocks in registers",
    "vec4": "Warp's arrays are read element by element (wp.vec4 loads need a vec4 array of k / 4 entries); "
            "tile_load vectorises its own loads (tile-api)",
    "dot-blocked": "Warp's arrays are read element by element (no vector loads along k of a float array); "
                   "simt-tiled is the same register block of dot products, read a float at a time",
    "prefetch": "Warp exposes no asynchronous copies or double-buffered shared tiles to SIMT code; "
                "tile-prefetch double-buffers through the tile API",
}
