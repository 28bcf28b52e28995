"""conv2d in GLSL compute (kernels/conv2d/conv2d.comp): one shader entry per variant, selected by
a KERNEL_* define, on the launch geometry every language shares."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from gpgpu.backends import occupancy
from gpgpu.errors import Skip
from gpgpu.workloads.common import group_shape
from gpgpu.workloads.conv2d import own_traffic
from gpgpu.workloads.conv2d.geometry import defines, grid, require_local_memory
from gpgpu.workloads.spec import Cell, Launch

KERNEL_FILE = "conv2d/conv2d.comp"
ENTRIES = {"direct": "KERNEL_DIRECT", "local-tile": "KERNEL_LOCAL", "image": "KERNEL_IMAGE"}
SRC, DST, MASK_SSBO = 0, 1, 2  # storage-buffer bindings in conv2d.comp
MASK_UBO, TEXTURE_UNIT = 0, 0


def setup(cell: Cell, device, inputs: dict) -> Launch:
    """Build, allocate, upload and poison; return the launch (nothing here is timed)."""
    info, side = device.info, cell.p["size"]
    if cell.variant == "image" and cell.p["host_memory"] != "copy":
        raise Skip(f"host_memory={cell.p['host_memory']}: the image variant uploads into a "
                   "texture (glTexSubImage2D, copy only)")
    gx, gy = group_shape(cell.p["group"], info.max_work_group_size, info.max_work_item_sizes)
    shared = require_local_memory(cell, gx, gy, info.local_mem_bytes) if cell.variant == "local-tile" else 0
    groups = _dispatch(cell, info, gx, gy)
    program = device.build(KERNEL_FILE, {**defines(cell, inputs["mask"], gx, gy), ENTRIES[cell.variant]: 1},
                           shared)
    src = (TextureInput(device, inputs["image"]) if cell.variant == "image"
           else device.input_buffer(inputs["image"], cell.p["host_memory"]))
    bind_mask = _mask(device, cell, inputs["mask"].reshape(-1))
    out = device.empty((side, side), np.float32)
    device.fill(out, np.nan, side * side)  # poisoned: a shader that writes nothing fails
    run = _runner(cell, program, src, out, bind_mask, groups)

    def end_to_end() -> None:
        src.upload()
        run()
        device.download(out, (side, side), np.float32)

    report = device.kernel_report(program)
    return Launch(
        run=run,
        outputs=lambda: {"image": device.download(out, (side, side), np.float32)},
        end_to_end=end_to_end,
        own_traffic=own_traffic(cell, gx, gy),
        occupancy=occupancy.describe(info, gx * gy, None, shared,
                                     **{k: v for k, v in report.items() if k != "shared_bytes"}),
        launch_shape={"global_size": [groups[0] * gx, groups[1] * gy], "local_size": [gx, gy],
                      "dispatch": list(groups)},
    )


def _dispatch(cell: Cell, info, gx: int, gy: int) -> tuple[int, int]:
    """The 2-D grid of work-groups; one past GL_MAX_COMPUTE_WORK_GROUP_COUNT is a skip (GL
    would run nothing and only flag GL_INVALID_VALUE)."""
    bx, by = grid(cell, gx, gy)
    max_x, max_y = info.max_dispatch[0], info.max_dispatch[1]
    if bx > max_x or by > max_y:
        raise Skip(f"a {bx} x {by} dispatch exceeds GL_MAX_COMPUTE_WORK_GROUP_COUNT ({max_x} x {max_y})")
    return bx, by


def _mask(device, cell: Cell, mask: np.ndarray) -> Callable[[], None]:
    """Upload the mask where MASK_MODE reads it; return what binds it before a dispatch."""
    return device.bind_table(mask, cell.p["mask_memory"], MASK_SSBO, MASK_UBO)


def _runner(cell: Cell, program, src, out, bind_mask: Callable[[], None],
            groups: tuple[int, int]) -> Callable[[], None]:
    """The timed step: bind, set the uniforms (programs are cached across cells of other sizes,
    so every launch sets them), dispatch."""
    side = cell.p["size"]

    def run() -> None:
        bind_mask()
        if cell.variant == "image":
            src.arg.use(TEXTURE_UNIT)
        else:
            src.arg.bind_to_storage_buffer(SRC)
        out.bind_to_storage_buffer(DST)
        program.set_uniforms(width=side, height=side)
        program.run_groups(*groups)

    return run


def _texture(device, side: int) -> Any:
    """A side x side GL_R32F texture, CLAMP_TO_EDGE on both axes, NEAREST filtering, no mipmaps."""
    import moderngl  # the GL backend's optional extra: imported only once a texture is made

    tex = device.ctx.texture((side, side), 1, dtype="f4")
    tex.filter = (moderngl.NEAREST, moderngl.NEAREST)  # complete at level 0
    tex.repeat_x = tex.repeat_y = False  # moderngl's CLAMP_TO_EDGE
    return tex


class TextureInput:
    """The source image as a sampled GL_R32F texture, uploaded by glTexSubImage2D (the only host
    strategy a texture has here: persistent mappings back buffers, not textures)."""

    def __init__(self, device, host: np.ndarray):
        self.device, self.host = device, np.ascontiguousarray(host, dtype=np.float32)
        self.arg = _texture(device, host.shape[0])
        self.upload()
        device.synchronize()

    def upload(self) -> None:
        self.arg.write(self.host)


IMPLEMENTATIONS = {variant: setup for variant in ENTRIES}
UNSUPPORTED: dict[str, str] = {}
