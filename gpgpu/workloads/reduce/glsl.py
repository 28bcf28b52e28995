"""reduce in GLSL compute (kernels/reduce/reduce.comp): the variants of reduce.cl, one shader entry
per variant selected by a KERNEL_* define, on the launch geometry every language shares."""

from __future__ import annotations

import numpy as np

from gpgpu.backends import occupancy
from gpgpu.errors import Skip
from gpgpu.workloads.common import require_local_size
from gpgpu.workloads.reduce import local_extra_words, require_local_memory
from gpgpu.workloads.reduce.geometry import (
    Plan,
    defines,
    plan,
    require_compensable,
    require_vector_width,
)
from gpgpu.workloads.reduce.host import kernel_launch
from gpgpu.workloads.spec import Cell, Launch

KERNEL_FILE = "reduce/reduce.comp"
PASS1 = {"atomic": "KERNEL_ATOMIC", "tree-local": "KERNEL_TREE", "coarsened": "KERNEL_COARSE",
         "vec4": "KERNEL_VEC4", "subgroup": "KERNEL_SUBGROUP", "private": "KERNEL_PRIVATE",
         "compensated": "KERNEL_COMPENSATED"}
PAIRS = 5  # the (sum, error) pairs of the compensated variant
VEC4_LOADS = ("vec4", "private")  # n arrives as a count of vec4s
NO_SHARED = ("atomic", "private")
NATIVE_ADD = "atomicAdd(float) (GL_NV_shader_atomic_float)"
CAS_LOOP = "atomicCompSwap loop on the float's bits"
# An input past CHUNK_BYTES is held in buffers of that size, one pass-1 dispatch each, all writing
# one partials array. Tried because NVIDIA's GL read a 1 GiB input at 2.24 TB/s and a 512 MiB one
# at 2.90 (H100, reports/reference/h100-2026-12-25b); two 512 MiB chunks read 2.23 TB/s
# (h100-2026-12-25c): the total input, not one buffer's size, is what GL is slow at. No gain
# measured; it changes nothing at or below 512 MiB. benchmarks/gpu-box/gl_read_size.py on an H200
# (h200-2026-12-25d): once a process has made 768 MiB of GL buffers, even a 512 MiB read slows
# from 3.74 to 1.65 TB/s, so no split of one input can help.
CHUNK_BYTES = 2**29


def setup(cell: Cell, device, inputs: dict) -> Launch:
    """Build, allocate, upload and poison; return the launch (nothing here is timed)."""
    info = device.info
    use_subgroups = cell.variant == "subgroup"
    if use_subgroups and not info.features.get("subgroups"):
        raise Skip(f"{info.name} has no GL_KHR_shader_subgroup arithmetic in compute shaders")
    require_vector_width(cell, (4,), "GLSL vectors have at most 4 components")
    require_compensable(cell)
    pl = plan(cell)
    ls = pl.local_size
    device.require_loop(pl.items_per_thread, "the per-work-item loop")
    require_local_size(ls, info.max_work_group_size, "GL_MAX_COMPUTE_WORK_GROUP_INVOCATIONS")
    require_local_size(ls, info.max_work_item_sizes[0], "GL_MAX_COMPUTE_WORK_GROUP_SIZE.x")
    atomic = _atomic_kind(cell, pl, info)
    base = defines(cell, pl, use_subgroups)
    shared = 0 if cell.variant in NO_SHARED else 4 * pl.local_size  # scratch[LOCAL_SIZE]
    pad = {}
    if cell.variant == "tree-local":  # plus the local_extra pad, against the driver's limit
        shared = require_local_memory(cell, shared, info.local_mem_bytes, "GL_MAX_COMPUTE_SHARED_MEMORY_SIZE")
        pad = {"LOCAL_EXTRA_WORDS": local_extra_words(cell)} if local_extra_words(cell) else {}
    pass1 = device.build(KERNEL_FILE, {**base, PASS1[cell.variant]: 1,
                                       "FLOAT_ATOMIC_ADD": int(atomic == NATIVE_ADD), **pad}, shared)
    pass2 = "KERNEL_COMPENSATED_PAIRS" if cell.variant == "compensated" else "KERNEL_PARTIALS"
    finish = (device.build(KERNEL_FILE, {**base, pass2: 1, "FLOAT_ATOMIC_ADD": 0},
                           4 * pl.local_size) if pl.partials else None)
    spans = chunk_spans(cell.p["n"], CHUNK_BYTES)
    grid = device.grid(chunk_plan(cell, spans[0][1]).groups)  # a launch the device cannot take: a skip, here

    chunks = make_chunks(device, cell, inputs, spans)
    out = device.empty(1, np.float32)
    pair_floats = 2 if cell.variant == "compensated" else 1  # (sum, error) pairs
    total_partials = sum(c.pl.partials for c in chunks)
    partials = device.empty(max(total_partials, 1) * pair_floats, np.float32)
    device.fill(out, np.nan, 1)  # poisoned: a kernel that writes nothing fails
    device.fill(partials, np.nan, max(total_partials, 1) * pair_floats)
    target = partials if pl.partials else out

    def run() -> None:
        for chunk in chunks:
            chunk.dispatch(pass1, target, partials)
        if finish is not None:
            device.barrier()  # pass 2 reads what pass 1 wrote
            finish.dispatch(1, {0: partials, 2: out, PAIRS: partials}, n=total_partials)

    report = device.kernel_report(pass1)
    x = Inputs([c.x for c in chunks])
    y = Inputs([c.y for c in chunks]) if "y" in inputs else x
    # the chunks' partials fold in the same second pass: each chunk adds at most one level
    chain = pl.serial_chain + len(chunks) - 1
    return kernel_launch(device, cell, pl, x, y, out, run,
                         occupancy.describe(info, pl.local_size, None, shared,
                                            **{k: v for k, v in report.items() if k != "shared_bytes"}),
                         serial_chain=chain, dispatch=list(grid), atomic=atomic, chunks=len(chunks))


def chunk_spans(n: int, chunk_bytes: int) -> list[tuple[int, int]]:
    """(first element, count) of each chunk of an n-float input: whole chunks of chunk_bytes (a
    multiple of 4 floats, so only the last chunk has a tail past its whole vec4s), then the rest."""
    per = max(4, chunk_bytes // 4 // 4 * 4)
    return [(start, min(per, n - start)) for start in range(0, n, per)]


def chunk_plan(cell: Cell, count: int) -> Plan:
    """Pass 1's plan over one chunk of `count` elements."""
    params = tuple((k, count if k == "n" else v) for k, v in cell.params)
    return plan(Cell(cell.workload, cell.variant, cell.device, params))


def make_chunks(device, cell: Cell, inputs: dict, spans: list[tuple[int, int]]) -> list["_Chunk"]:
    """The input's chunks in order, each writing its partials after the ones before it."""
    chunks, offset = [], 0
    for start, count in spans:
        chunks.append(_Chunk(device, cell, inputs, start, count, offset))
        offset += chunks[-1].pl.partials
    return chunks


class _Chunk:
    """One buffer of the input (and of y, for dot), its own pass-1 plan, and where its partials go."""

    def __init__(self, device, cell: Cell, inputs: dict, start: int, count: int, offset: int):
        self.pl = chunk_plan(cell, count)
        self.variant, self.count, self.offset = cell.variant, count, offset
        strategy = cell.p["host_memory"]
        self.x = device.input_buffer(inputs["x"][start:start + count], strategy)
        self.y = device.input_buffer(inputs["y"][start:start + count], strategy) if "y" in inputs else self.x

    def dispatch(self, pass1, target, partials) -> None:
        x, y, groups = self.x.arg, self.y.arg, self.pl.groups
        if self.variant in VEC4_LOADS:  # whole vec4s at 0/1, the same buffers as floats at 3/4 (the tail)
            pass1.dispatch(groups, {0: x, 1: y, 2: target, 3: x, 4: y}, n=self.count // 4,
                           n_total=self.count, partial_offset=self.offset)
        elif self.variant == "compensated":
            pass1.dispatch(groups, {0: x, 1: y, PAIRS: partials}, n=self.count, partial_offset=self.offset)
        else:
            pass1.dispatch(groups, {0: x, 1: y, 2: target}, n=self.count, partial_offset=self.offset)


class Inputs:
    """The chunks' buffers of one input as one: upload() places all of them (the end-to-end step)."""

    def __init__(self, parts: list):
        self.parts = parts

    def upload(self) -> None:
        for part in self.parts:
            part.upload()


def _atomic_kind(cell: Cell, pl: Plan, info) -> str | None:
    """How this launch combines into one word: None (no atomics), a native float add for sums
    where the driver has GL_NV_shader_atomic_float, else the compare-and-swap loop."""
    if pl.partials:
        return None
    if cell.p["op"] in ("sum", "dot") and info.features.get("float_atomics"):
        return NATIVE_ADD
    return CAS_LOOP


IMPLEMENTATIONS = {name: setup for name in PASS1}
UNSUPPORTED: dict[str, str] = {}
