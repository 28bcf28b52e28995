"""blur in GLSL compute (kernels/blur/blur.comp): the variants of blur.cl, one shader entry per
pass selected by a KERNEL_* define, on the launch geometry every language shares."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from gpgpu import occupancy
from gpgpu.errors import Skip
from gpgpu.workloads.blur import merged_taps, own_traffic, serial_chain
from gpgpu.workloads.blur.geometry import defines, grid, group_shape, require_local_memory
from gpgpu.workloads.reduce.host import require_host_memory
from gpgpu.workloads.spec import Cell, Launch

KERNEL_FILE = "blur/blur.comp"
PASSES = {"direct-2d": ("KERNEL_DIRECT",), "separable-global": ("KERNEL_ROWS", "KERNEL_COLUMNS"),
          "separable-local": ("KERNEL_ROWS_LOCAL", "KERNEL_COLUMNS_LOCAL"),
          "fused-local": ("KERNEL_FUSED_LOCAL",),
          "image": ("KERNEL_ROWS_IMAGE", "KERNEL_COLUMNS_IMAGE"),
          "linear-sampling": ("KERNEL_ROWS_LINEAR", "KERNEL_COLUMNS_LINEAR")}
TEXTURE_VARIANTS = ("image", "linear-sampling")
FILTER_TOLERANCE = 1e-3  # bilinear hardware keeps 8 fractional bits of the sample position
SRC, DST, WEIGHTS_SSBO = 0, 1, 2  # storage-buffer bindings in blur.comp
WEIGHTS_UBO, TEXTURE_UNIT, IMAGE_UNIT = 0, 0, 0


def setup(cell: Cell, device, inputs: dict) -> Launch:
    """Build, allocate, upload and poison; return the launch (nothing here is timed)."""
    info, side = device.info, cell.p["size"]
    require_host_memory(cell, device)
    if cell.variant in TEXTURE_VARIANTS and cell.p["host_memory"] != "copy":
        raise Skip(f"host_memory={cell.p['host_memory']}: the image variant uploads into a "
                   "texture (glTexSubImage2D, copy only)")
    gx, gy = group_shape(cell, info.max_work_group_size, info.max_work_item_sizes)
    shared = (require_local_memory(cell, gx, gy, info.local_mem_bytes)
              if cell.variant in ("separable-local", "fused-local") else 0)
    bx, by = _dispatch(cell, info, gx, gy)
    weights = _weight_values(cell, inputs)
    base = defines(cell, weights, gx, gy)
    if cell.variant == "linear-sampling":
        base.update(MERGED=len(weights) // 2, WEIGHT_COUNT=len(weights))
    programs = [device.build(KERNEL_FILE, {**base, entry: 1}, shared) for entry in PASSES[cell.variant]]

    linear = cell.variant == "linear-sampling"
    src = (TextureInput(device, inputs["image"], linear) if cell.variant in TEXTURE_VARIANTS
           else device.input_buffer(inputs["image"], cell.p["host_memory"]))
    bind_weights = _weights(device, cell, weights)
    out = device.empty((side, side), np.float32)
    device.fill(out, np.nan, side * side)  # poisoned: a pass that writes nothing fails
    middle = _intermediate(device, cell, side)
    run = _runner(device, cell, programs, src, middle, out, bind_weights, (bx, by))

    def end_to_end() -> None:
        src.upload()
        run()
        device.download(out, (side, side), np.float32)

    report = device.kernel_report(programs[0])
    return Launch(
        run=run,
        outputs=lambda: {"image": device.download(out, (side, side), np.float32)},
        end_to_end=end_to_end,
        own_traffic=own_traffic(cell),
        occupancy=occupancy.describe(info, gx * gy, None, shared,
                                     **{k: v for k, v in report.items() if k != "shared_bytes"}),
        launch_shape={"global_size": [bx * gx, by * gy], "local_size": [gx, gy],
                      "dispatch": [bx, by], "serial_chain": serial_chain(cell),
                      **({"filter_tolerance": FILTER_TOLERANCE} if linear else {})},
    )


def _dispatch(cell: Cell, info, gx: int, gy: int) -> tuple[int, int]:
    """The 2-D grid of work-groups; one past GL_MAX_COMPUTE_WORK_GROUP_COUNT is a skip (GL
    would run nothing and only flag GL_INVALID_VALUE)."""
    bx, by = grid(cell, gx, gy)
    max_x, max_y = info.max_dispatch[0], info.max_dispatch[1]
    if bx > max_x or by > max_y:
        raise Skip(f"a {bx} x {by} dispatch exceeds GL_MAX_COMPUTE_WORK_GROUP_COUNT "
                   f"({max_x} x {max_y})")
    return bx, by


def _weight_values(cell: Cell, inputs: dict) -> np.ndarray:
    """The floats WEIGHT(k) reads: the taps, or linear-sampling's interleaved (offset, weight)."""
    if cell.variant != "linear-sampling":
        return inputs["weights"]
    if cell.p["data"] == "integer":
        raise Skip("linear-sampling rounds tap positions in the filter: the exact integer case does not apply")
    return merged_taps(inputs["weights64"]).astype(np.float32).reshape(-1)


def _weights(device, cell: Cell, weights: np.ndarray) -> Callable[[], None]:
    """Upload the weights where WEIGHTS_MODE reads them; return what binds them before a pass."""
    mode = cell.p["weights"]
    if mode == "compile-time":
        return lambda: None  # baked into the shader as WEIGHT_LIST
    if mode == "global":
        ssbo = device.input_buffer(weights, "copy")
        return lambda: ssbo.arg.bind_to_storage_buffer(WEIGHTS_SSBO)
    # std140 vec4 array: pad the taps to a whole number of vec4s
    padded = np.zeros(-(-len(weights) // 4) * 4, np.float32)
    padded[:len(weights)] = weights
    ubo = device.ctx.buffer(padded.tobytes())
    return lambda: ubo.bind_to_uniform_block(WEIGHTS_UBO)


def _intermediate(device, cell: Cell, side: int) -> Any:
    """The row pass's output: a buffer, an r32f texture the column pass samples, or nothing."""
    if cell.variant in TEXTURE_VARIANTS:
        return _texture(device, side, cell.variant == "linear-sampling")
    single_pass = cell.variant in ("direct-2d", "fused-local")
    return None if single_pass else device.empty((side, side), np.float32)


def _texture(device, side: int, linear: bool = False) -> Any:
    """A side x side GL_R32F texture with CLAMP_TO_EDGE, sampled NEAREST (as blur.cl's sampler)
    or LINEAR (linear-sampling)."""
    import moderngl  # the GL backend's optional extra: imported only once a texture is made

    tex = device.ctx.texture((side, side), 1, dtype="f4")
    mode = moderngl.LINEAR if linear else moderngl.NEAREST
    tex.filter = (mode, mode)  # no mipmaps: complete at level 0
    tex.repeat_x = tex.repeat_y = False
    return tex


def _runner(device, cell: Cell, programs: list, src, middle, out, bind_weights: Callable[[], None],
            groups: tuple[int, int]) -> Callable[[], None]:
    """The timed step: one or two dispatches, a memory barrier between dependent passes."""
    side = cell.p["size"]
    dims = {"width": side, "height": side}

    def launch(program, read, write) -> None:
        bind_weights()
        if cell.variant in TEXTURE_VARIANTS:
            read.use(TEXTURE_UNIT)
            if write is middle:
                write.bind_to_image(IMAGE_UNIT, read=False, write=True)
            else:
                write.bind_to_storage_buffer(DST)
        else:
            read.bind_to_storage_buffer(SRC)
            write.bind_to_storage_buffer(DST)
        # build() caches programs across cells of other sizes: set the uniforms every launch
        program.set_uniforms(**dims)
        program.run_groups(*groups)

    def run() -> None:
        if len(programs) == 1:
            launch(programs[0], src.arg, out)
            return
        launch(programs[0], src.arg, middle)
        device.barrier()  # the column pass reads what the row pass wrote (texture fetch too)
        launch(programs[1], middle, out)

    return run


class TextureInput:
    """The source image as a sampled GL_R32F texture, uploaded by glTexSubImage2D (the only host
    strategy a texture has here: persistent mappings back buffers, not textures)."""

    def __init__(self, device, host: np.ndarray, linear: bool = False):
        self.device, self.host = device, np.ascontiguousarray(host, dtype=np.float32)
        self.arg = _texture(device, host.shape[0], linear)
        self.upload()
        device.synchronize()

    def upload(self) -> None:
        self.arg.write(self.host)


IMPLEMENTATIONS = {name: setup for name in PASSES}
UNSUPPORTED: dict[str, str] = {}
