"""gemm in GLSL compute (kernels/gemm/gemm.comp), on the launch geometry every language shares.

Mesa's llvmpipe ends every shader loop after 65535 trips (nested loops counted together), silently:
there k is split into chunks (TilePlan.k_chunks), each one dispatch, the partial sums carried
between them in out (float32: the same additions in the same order as one pass), the last chunk
finishing the outputs. GLSL has no vector wider than vec4 and no unaligned vector load: vec4 reads
X and W as vec4 only where K % 4 == 0 (every row then starts on a vec4), else as floats. Half
storage packs two halves to a uint32 word (GLSL 4.3 has no 16-bit buffer type without an
extension); the shader unpacks them."""

from __future__ import annotations

import numpy as np

from gpgpu.backends import occupancy
from gpgpu.errors import Skip
from gpgpu.workloads.gemm.geometry import own_traffic, plan
from gpgpu.workloads.spec import Cell, Launch

KERNEL_FILE = "gemm/gemm.comp"
ACCUMULATE, LAST = 1, 2  # chunk_flags
EPILOGUE_GROUP = (64, 1)


def stored(host: np.ndarray) -> np.ndarray:
    """An input as its buffer holds it: float32 as it is; float16 packed two halves to a uint32
    word (the shader's unpackHalf2x16), padded with a zero half to whole words."""
    flat = np.ascontiguousarray(host).reshape(-1)
    if flat.dtype == np.float32:
        return flat
    words = np.zeros(2 * -(-flat.size // 2), np.float16)
    words[:flat.size] = flat
    return words.view(np.uint32)


class Layer:
    def __init__(self, cell: Cell, device, inputs: dict):
        info = device.info
        self.device, self.pl = device, plan(cell)
        pl = self.pl
        if pl.vec4 and pl.lanes != 4:
            raise Skip(f"vector={pl.lanes}: GLSL vectors have at most 4 components")
        pl.check_launch(info.max_work_group_size, info.max_work_item_sizes, info.local_mem_bytes,
                     "GL_MAX_COMPUTE_WORK_GROUP_INVOCATIONS")
        self.chunks = pl.k_chunks(info.features.get("loop_limit"))
        longest = max(end - begin for begin, end in self.chunks)
        device.require_loop(pl.loop_iterations(longest), "one dispatch's k loop")  # a guard: chunks fit
        groups_n, groups_m = pl.groups
        self.groups_n, self.group_count = groups_n, groups_n * groups_m
        self.grid = device.grid(self.group_count)  # a launch the device cannot take is a skip, here
        flags = {**pl.defines(suffix=""), "VEC4_GLOBAL": int(pl.vec4 and pl.k % 4 == 0), "KERNEL_EPILOGUE": 0}
        self.program = device.build(KERNEL_FILE, flags, pl.local_bytes)
        self.epilogue = None
        if not pl.fused:
            gx, gy = EPILOGUE_GROUP
            self.epilogue = device.build(KERNEL_FILE, {**flags, "KERNEL_NAIVE": 0, "KERNEL_EPILOGUE": 1,
                                                       "GX": gx, "GY": gy}, 0)
            self.epilogue_groups = (-(-pl.n // gx), -(-pl.m // gy))
        for name, nbytes in (("x", pl.element * pl.m * pl.k), ("w", pl.element * pl.n * pl.k),
                             ("out", 4 * pl.m * pl.n)):
            device.check_storage(nbytes, f"{name}, a buffer")
        self.x, self.w, self.b = (device.empty(stored(inputs[name]).shape, np.uint32 if name != "b" else np.float32)
                                  for name in ("x", "w", "b"))
        self.upload(inputs)
        self.out = device.empty((pl.m, pl.n), np.float32)
        device.fill(self.out, np.nan, pl.m * pl.n)  # poisoned: an output nobody writes fails the check
        device.synchronize()

    def upload(self, inputs: dict) -> None:
        self.device.barrier()
        for buffer, name in ((self.x, "x"), (self.w, "w"), (self.b, "b")):
            buffer.write(stored(inputs[name]))

    def run(self) -> None:
        pl, last = self.pl, len(self.chunks) - 1
        buffers = {0: self.x, 1: self.w, 2: self.b, 3: self.out, 4: self.x, 5: self.w}
        sizes = dict(M=pl.m, N=pl.n, K=pl.k)
        for index, (begin, end) in enumerate(self.chunks):
            flags = (ACCUMULATE if index else 0) | (LAST if index == last else 0)
            self.program.dispatch(self.group_count, buffers, **sizes, groups_n=self.groups_n, k_begin=begin,
                                  k_end=end, chunk_flags=flags)
            self.device.barrier()  # the next chunk, or the epilogue, reads out
        if self.epilogue is not None:
            groups_n, groups_m = self.epilogue_groups
            self.epilogue.dispatch(groups_n * groups_m, buffers, **sizes, groups_n=groups_n, chunk_flags=LAST)
            self.device.barrier()

    def read(self) -> np.ndarray:
        return self.device.download(self.out, (self.pl.m, self.pl.n), np.float32)


def setup(cell: Cell, device, inputs: dict) -> Launch:
    layer = Layer(cell, device, inputs)
    pl = layer.pl

    def end_to_end() -> None:
        layer.upload(inputs)
        layer.run()
        layer.read()

    report = device.kernel_report(layer.program)
    return Launch(
        run=layer.run,
        outputs=lambda: {"out": layer.read()},
        end_to_end=end_to_end,
        own_traffic=own_traffic(pl),
        occupancy=occupancy.describe(device.info, pl.local_size, None, pl.local_bytes,
                                     **{k: v for k, v in report.items() if k != "shared_bytes"}),
        launch_shape={**pl.launch_shape(), "dispatch": list(layer.grid), "k_chunks": len(layer.chunks),
                      "vec4_global_loads": bool(pl.vec4 and pl.k % 4 == 0)},
    )


IMPLEMENTATIONS = {v: setup for v in ("naive", "tiled-local", "blocked-1d", "blocked-2d", "vec4", "prefetch",
                                      "dot-blocked")}
