"""softmax in NVIDIA Warp (kernels/softmax/softmax_warp.py), on the launch geometry every language shares.

A work-group per row is a tile kernel whose block's threads stride over the row by the block_dim
Warp really launches: local_size on CUDA, 1 on the CPU, where one thread walks the whole row (the
chains the check allows follow that block_dim). local_size means nothing on warp:cpu: the harness
runs the first value swept there. Warp and its kernels are imported inside setup, so listing this
module's variants works without Warp installed."""

from __future__ import annotations

import math

import numpy as np

from gpgpu.backends import kernelsrc, occupancy
from gpgpu.workloads.common import require_local_size
from gpgpu.workloads.softmax.geometry import GROUP, Plan, plan
from gpgpu.workloads.spec import Cell, Launch

KERNELS = "softmax/softmax_warp.py"
WARP_SIZE = 32
EXP_ULPS = 3  # CUDA's expf is 2 ulp, the CPU's libm expf about 1: 3 bounds both


def setup(cell: Cell, device, inputs: dict) -> Launch:
    kernels = kernelsrc.warp_module(KERNELS)
    info, x_host = device.info, inputs["x"]
    pl = plan(cell)
    if info.kind != "cpu":
        require_local_size(pl.local_size, info.max_work_group_size, "Warp's CUDA block limit")
    block_dim = device.effective_block_dim(pl.local_size)
    x = device.input_buffer(x_host, cell.p["host_memory"])
    y = device.empty(x_host.shape, np.float32)
    device.fill(y, np.nan)  # poisoned: an element nobody writes fails the check
    if pl.mapping == GROUP:
        command = device.launch(kernels.group_kernel(pl.online), [pl.rows], [x.arg, y, pl.cols],
                                block_dim=pl.local_size, tiled=True)
    else:
        command = device.launch(kernels.item_kernel(pl.online), pl.global_size, [x.arg, y, pl.rows, pl.cols],
                                block_dim=pl.local_size)

    def end_to_end() -> None:
        x.upload()
        command.launch()
        device.download(y, x_host.shape, np.float32)

    return Launch(
        run=command.launch,
        outputs=lambda: {"y": device.download(y, x_host.shape, np.float32)},
        end_to_end=end_to_end,
        own_traffic=pl.own_traffic,
        occupancy=occupancy.describe(info, pl.local_size, None, shared_estimate(pl, block_dim),
                                     block_dim=block_dim, shared_bytes_source="estimate"),
        launch_shape={**pl.launch_shape(), "block_dim": block_dim,
                      "items_per_work_item": items_per_thread(pl, block_dim)},
        check_context=check_context(pl, block_dim),
    )


def items_per_thread(pl: Plan, block_dim: int) -> int:
    return math.ceil(pl.cols / block_dim) if pl.mapping == GROUP else pl.cols


def check_context(pl: Plan, block_dim: int) -> dict:
    """The plan's chains for the block_dim Warp launches: a thread's share of the row, then the
    tile sum (a shuffle tree per warp, the warps' values folded in turn); online, each thread's
    pair is rescaled once more to the block's max."""
    if pl.mapping != GROUP:
        return pl.check_context(EXP_ULPS)
    items = items_per_thread(pl, block_dim)
    tree = 0 if block_dim == 1 else (math.ceil(math.log2(min(block_dim, WARP_SIZE)))
                                     + math.ceil(block_dim / WARP_SIZE) - 1)
    return {"serial_chain": items + tree, "rescale_chain": items + 1 if pl.online else 0,
            "exp_ulps": EXP_ULPS, "exp_ulps_per_arg": 0}


def shared_estimate(pl: Plan, block_dim: int) -> int:
    """Warp reports no per-kernel resources: one float per warp for each of the two tile
    reductions (the max, then the sum)."""
    if pl.mapping != GROUP or block_dim == 1:
        return 0
    return 2 * 4 * math.ceil(block_dim / WARP_SIZE)


IMPLEMENTATIONS = {"three-pass": setup, "online": setup}
UNSUPPORTED: dict[str, str] = {}
