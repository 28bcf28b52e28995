"""mlp in GLSL compute: gemm's shader (kernels/gemm/gemm.comp) per dense layer and softmax's
(kernels/softmax/softmax.comp) for the output, dispatched in order with a barrier between them.
llvmpipe's loop limit is met as gemm meets it (k-chunks; the layers here are at most 128 deep, so
one chunk in practice). GLSL vectors stop at 4 lanes."""

from __future__ import annotations

import numpy as np

from gpgpu.backends import occupancy
from gpgpu.errors import Skip
from gpgpu.workloads.mlp import layer_params
from gpgpu.workloads.mlp.chain import SOFTMAX_LOCAL, launch_shape, own_traffic, plans, softmax_defines
from gpgpu.workloads.spec import Cell, Launch

GEMM_FILE, SOFTMAX_FILE = "gemm/gemm.comp", "softmax/softmax.comp"
ACCUMULATE, LAST = 1, 2  # gemm.comp's chunk_flags


def buffer_of(device, host: np.ndarray):
    buffer = device.empty(host.shape, np.float32)
    buffer.write(np.ascontiguousarray(host, np.float32))
    return buffer


def layer_step(device, pl, source, w, b, out):
    """One dense layer as its dispatches (one per k-chunk)."""
    info = device.info
    pl.check_launch(info.max_work_group_size, info.max_work_item_sizes, info.local_mem_bytes,
                    "GL_MAX_COMPUTE_WORK_GROUP_INVOCATIONS")
    chunks = pl.k_chunks(info.features.get("loop_limit"))
    device.require_loop(pl.loop_iterations(max(e - s for s, e in chunks)), "one dispatch's k loop")
    groups_n, groups_m = pl.groups
    count = groups_n * groups_m
    device.grid(count)
    flags = {**pl.defines(suffix=""), "VEC4_GLOBAL": int(pl.vec4 and pl.k % 4 == 0), "KERNEL_EPILOGUE": 0}
    program = device.build(GEMM_FILE, flags, pl.local_bytes)
    bound = {0: source, 1: w, 2: b, 3: out, 4: source, 5: w}
    last = len(chunks) - 1

    def run() -> None:
        for index, (begin, end) in enumerate(chunks):
            chunk = (ACCUMULATE if index else 0) | (LAST if index == last else 0)
            program.dispatch(count, bound, M=pl.m, N=pl.n, K=pl.k, groups_n=groups_n, k_begin=begin, k_end=end,
                             chunk_flags=chunk)
            device.barrier()

    return run, program


def setup(cell: Cell, device, inputs: dict) -> Launch:
    if cell.variant == "blocked" and cell.p["vector"] != 4:
        raise Skip(f"vector={cell.p['vector']}: GLSL vectors have at most 4 components")
    layers = plans(cell, inputs, 4 if cell.variant == "blocked" else None)
    batch, classes = cell.p["batch"], layers[-1].n
    x = buffer_of(device, inputs["x"])
    steps, programs, source = [], [], x
    for pl, (w, b) in zip(layers, layer_params(inputs)):
        out = device.empty((batch, pl.n), np.float32)
        run, program = layer_step(device, pl, source, buffer_of(device, w), buffer_of(device, b), out)
        steps.append(run)
        programs.append(program)
        source = out
    softmax = device.build(SOFTMAX_FILE, softmax_defines(), 0)
    probs = device.empty((batch, classes), np.float32)
    device.fill(probs, np.nan, batch * classes)  # poisoned: a row nobody writes fails the check
    groups = -(-batch // SOFTMAX_LOCAL)
    logits = source
    device.synchronize()

    def run() -> None:
        for step in steps:
            step()
        softmax.dispatch(groups, {0: logits, 1: probs}, rows=batch, cols=classes)
        device.barrier()

    def read() -> np.ndarray:
        return device.download(probs, (batch, classes), np.float32)

    def end_to_end() -> None:
        device.barrier()
        x.write(np.ascontiguousarray(inputs["x"], np.float32))
        run()
        read()

    report = device.kernel_report(programs[0])
    return Launch(
        run=run,
        outputs=lambda: {"p": read()},
        end_to_end=end_to_end,
        own_traffic=own_traffic(layers),
        occupancy=occupancy.describe(device.info, layers[0].local_size, None, layers[0].local_bytes,
                                     **{k: v for k, v in report.items() if k != "shared_bytes"}),
        launch_shape=launch_shape(layers),
    )


IMPLEMENTATIONS = {"naive": setup, "blocked": setup}
UNSUPPORTED: dict[str, str] = {}
