"""The layer chain every kernel backend of mlp runs, in the gemm kernels' terms: one gemm call per
dense layer (ReLU on the hidden ones, none on the logits), then a softmax over each row. Which gemm
kernel, and its launch, comes from the cell (gpgpu/workloads/shared/gemm_tiles)."""

from __future__ import annotations

from gpgpu.workloads.common import parse_group
from gpgpu.workloads.mlp import layer_params
from gpgpu.workloads.shared import gemm_tiles
from gpgpu.workloads.shared.gemm_tiles import TilePlan
from gpgpu.workloads.spec import Cell, Traffic

SOFTMAX_LOCAL = 64  # work-items per group of softmax's kernel, a row each
FLOAT = 4


def plans(cell: Cell, inputs: dict, lanes: int | None) -> list[TilePlan]:
    """A gemm plan per layer: M = the batch, N = the layer's outputs, K = its inputs."""
    batch, layers = cell.p["batch"], layer_params(inputs)
    out = []
    for index, (w, _) in enumerate(layers):
        n, k = w.shape
        activation = "relu" if index < len(layers) - 1 else "none"
        if cell.variant == "naive":
            gx, gy = parse_group(cell.p["group"])
            out.append(gemm_tiles.naive(batch, n, k, activation, gx, gy))
        else:
            out.append(gemm_tiles.tiled(batch, n, k, activation, cell.p["tile"], cell.p["block"], lanes))
    return out


def softmax_defines() -> dict[str, int]:
    """softmax's kernels: three-pass, a work-item per row (ten columns: nothing to share)."""
    return {"LOCAL_SIZE": SOFTMAX_LOCAL, "TREE_TOP": SOFTMAX_LOCAL, "ONLINE": 0, "ROW_PER_GROUP": 0}


def own_traffic(layers: list[TilePlan]) -> Traffic:
    """Each gemm reads its input once per column of tiles and its weights once per row of them, and
    writes its output; softmax reads the logits three times and writes the probabilities."""
    read = written = flops = 0
    for pl in layers:
        gn, gm = pl.groups
        if pl.tk == 0:  # naive: a row of X and a row of W per output
            read += FLOAT * 2 * pl.m * pl.n * pl.k
        else:
            read += FLOAT * (pl.m * pl.k * gn + pl.n * pl.k * gm)
        read += FLOAT * pl.n
        written += FLOAT * pl.m * pl.n
        flops += 2 * pl.m * pl.n * pl.k
    last = layers[-1]
    return Traffic(read + 3 * FLOAT * last.m * last.n, written + FLOAT * last.m * last.n, flops, kind="fma")


def launch_shape(layers: list[TilePlan]) -> dict:
    return {"layers": [pl.shape() for pl in layers], "softmax": "three-pass, a work-item per row",
            "kernel": "gemm_naive" if layers[0].tk == 0 else "gemm_tiled (vec4)" if layers[0].vec4 else "gemm_tiled"}
