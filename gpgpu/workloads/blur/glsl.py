"""blur in GLSL compute (kernels/blur/blur.comp): the variants of blur.cl, one shader entry per
pass selected by a KERNEL_* define, on the launch geometry every language shares.

Pixels: r32f as float and rgba32f as vec4 storage-buffer elements (std430), rgba8 as one uint
per pixel; textures GL_R32F / GL_RGBA32F / GL_RGBA8. Every sum, shared-memory tile and
intermediate (buffer or texture) is float32, so only the final rgba8 store rounds. Each
invocation writes `items_per_thread` consecutive pixels along x (and, sliding-private, walks
down `strip_rows` rows: the dispatch is geometry.grid's)."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from gpgpu.backends import occupancy
from gpgpu.errors import Skip
from gpgpu.workloads.blur import CHANNELS, PIXELS, WORKLOAD, merged_taps, own_traffic
from gpgpu.workloads.blur.geometry import (
    defines,
    fused_tile_bytes,
    grid,
    items_per_thread,
    local_tile_bytes,
    require_pixel,
)
from gpgpu.workloads.common import group_shape
from gpgpu.workloads.spec import Cell, Launch

KERNEL_FILE = "blur/blur.comp"
PASSES = {"direct-2d": ("KERNEL_DIRECT",), "separable-global": ("KERNEL_ROWS", "KERNEL_COLUMNS"),
          "separable-local": ("KERNEL_ROWS_LOCAL", "KERNEL_COLUMNS_LOCAL"),
          "fused-local": ("KERNEL_FUSED_LOCAL",),
          "sliding-private": ("KERNEL_SLIDING_PRIVATE",),
          "image": ("KERNEL_ROWS_IMAGE", "KERNEL_COLUMNS_IMAGE"),
          "linear-sampling": ("KERNEL_ROWS_LINEAR", "KERNEL_COLUMNS_LINEAR")}
SRC, DST, WEIGHTS_SSBO = 0, 1, 2  # storage-buffer bindings in blur.comp
WEIGHTS_UBO, TEXTURE_UNIT, IMAGE_UNIT = 0, 0, 0
FORMAT_FLOAT, FORMAT_RGBA8, FORMAT_TEXTURE = 0, 1, 2  # SRC_FORMAT / DST_FORMAT in blur.comp
POISON_RGBA8 = 0xFFFFFFFF  # every byte 0xFF: an unwritten pixel reads (255, 255, 255, 255)


def setup(cell: Cell, device, inputs: dict) -> Launch:
    """Build, allocate, upload and poison; return the launch (nothing here is timed)."""
    info, image = device.info, inputs["image"]
    pixel = require_pixel(cell, PIXELS, "GLSL")
    items = items_per_thread(cell, tuple(PASSES), "GLSL")
    if WORKLOAD.trait(cell, "image") and cell.p["host_memory"] != "copy":
        raise Skip(f"host_memory={cell.p['host_memory']}: the image variant uploads into a "
                   "texture (glTexSubImage2D, copy only)")
    gx, gy = group_shape(cell.p["group"], info.max_work_group_size, info.max_work_item_sizes)
    shared = require_shared_memory(cell, gx, gy, items, info.local_mem_bytes)
    bx, by = _dispatch(cell, info, gx, gy, items)
    weights = _weight_values(cell, inputs)
    base = {**defines(cell, weights, gx, gy), "CHANNELS": CHANNELS[pixel], "ITEMS": items}
    if WORKLOAD.trait(cell, "linear"):
        base.update(MERGED=len(weights) // 2, WEIGHT_COUNT=len(weights))
    strip = _strip_rows(cell)
    if cell.variant == "sliding-private":
        base["STRIP_ROWS"] = strip
        base["ROW_PER_TAP"] = int(cell.p["row_loads"] == "per-tap")
        base["PHASED_RING"] = int(phased_ring(info))
        device.require_loop(sliding_loop_iterations(cell.p["radius"], items, strip), "sliding-private's strip")
    programs = [device.build(KERNEL_FILE, {**base, **formats, entry: 1}, shared)
                for entry, formats in zip(PASSES[cell.variant], _pass_formats(cell.variant, pixel))]

    linear = WORKLOAD.trait(cell, "linear")
    src = (TextureInput(device, image, linear) if WORKLOAD.trait(cell, "image")
           else device.input_buffer(image, cell.p["host_memory"]))
    bind_weights = _weights(device, cell, weights)
    out = _output(device, image)
    middle = _intermediate(device, cell, image)
    run = _runner(device, cell, programs, src, middle, out, bind_weights, (bx, by))

    def download() -> np.ndarray:
        return device.download(out, image.shape, image.dtype)

    def end_to_end() -> None:
        src.upload()
        run()
        download()

    report = device.kernel_report(programs[0])
    return Launch(
        run=run,
        outputs=lambda: {"image": download()},
        end_to_end=end_to_end,
        own_traffic=own_traffic(cell),
        occupancy=occupancy.describe(info, gx * gy, None, shared,
                                     **{k: v for k, v in report.items() if k != "shared_bytes"}),
        launch_shape={"global_size": [bx * gx, by * gy], "local_size": [gx, gy],
                      "dispatch": [bx, by], "items_per_thread": items,
                      "group_pixels": [gx * items, gy * strip],
                      **({"strip_rows": strip, "ring": "phased" if base["PHASED_RING"] else "running"}
                         if cell.variant == "sliding-private" else {}),
                      },
    )


def phased_ring(info) -> bool:
    """sliding-private's ring of row blurs with constant slot indices (blur.comp's PHASED_RING):
    for NVIDIA's compiler, which keeps a ring indexed by a running head in local memory (that
    version ran 3x slower than blur.cl's registers on an H100; the phased one 1.4-2.9x faster
    than it, reports/reference/h100-2026-12-25b). Not for Mesa: it unrolls the phases too and
    then takes minutes over a vec4 ring (139 s for rgba32f, 3 items, r = 8)."""
    return "NVIDIA" in info.vendor.upper()


def sliding_loop_iterations(radius: int, items: int, strip_rows: int) -> int:
    """The iterations of sliding-private's row loop and the loops inside it (blur.comp): per
    output row a window of taps + items - 1 loads, items row sums and items column sums of taps."""
    taps = 2 * radius + 1
    return strip_rows * (taps + items - 1 + 2 * items * taps + items)


def _strip_rows(cell: Cell) -> int:
    """Output rows each invocation walks down: strip_rows for sliding-private, else 1."""
    return cell.p["strip_rows"] if cell.variant == "sliding-private" else 1


def require_shared_memory(cell: Cell, gx: int, gy: int, items: int, limit: int | None) -> int:
    """Shared bytes the local variants declare, or a Skip over the device limit. The tiles are
    gx * items pixels wide (geometry's require_local_memory assumes one pixel per work-item), a
    float or a vec4 per pixel."""
    if not WORKLOAD.trait(cell, "local"):
        return 0
    tile_bytes = fused_tile_bytes if cell.variant == "fused-local" else local_tile_bytes
    need = tile_bytes(cell, gx * items, gy)
    if limit is not None and need > limit:
        raise Skip(f"{cell.variant} needs {need} bytes of shared memory for group={cell.p['group']} "
                   f"items_per_thread={items} radius={cell.p['radius']} pixel={cell.p.get('pixel', 'r32f')}; "
                   f"GL_MAX_COMPUTE_SHARED_MEMORY_SIZE is {limit}")
    return need


def _pass_formats(variant: str, pixel: str) -> list[dict[str, object]]:
    """SRC_FORMAT / DST_FORMAT (and OUT_SCALE) of each pass: the image's own storage at the ends,
    float between the passes (the intermediate is never rounded)."""
    stored = FORMAT_RGBA8 if pixel == "rgba8" else FORMAT_FLOAT
    if WORKLOAD.variants[variant].has("image"):
        # an RGBA8 texture samples normalised: the sums stay in 0..1 until the final store
        scale = {"OUT_SCALE": "255.0"} if pixel == "rgba8" else {}
        return [{"SRC_FORMAT": FORMAT_TEXTURE, "DST_FORMAT": FORMAT_TEXTURE},
                {"SRC_FORMAT": FORMAT_TEXTURE, "DST_FORMAT": stored, **scale}]
    if len(PASSES[variant]) == 1:
        return [{"SRC_FORMAT": stored, "DST_FORMAT": stored}]
    return [{"SRC_FORMAT": stored, "DST_FORMAT": FORMAT_FLOAT},
            {"SRC_FORMAT": FORMAT_FLOAT, "DST_FORMAT": stored}]


def _output(device, image: np.ndarray) -> Any:
    """The result buffer in the input's storage, poisoned (NaN / 0xFF): a pass that writes
    nothing fails the check."""
    out = device.empty(image.shape, image.dtype)
    if image.dtype == np.uint8:
        device.fill_uint(out, POISON_RGBA8, image.size // 4)
    else:
        device.fill(out, np.nan, image.size)
    return out


def _dispatch(cell: Cell, info, gx: int, gy: int, items: int) -> tuple[int, int]:
    """The 2-D grid of work-groups, each gx * items pixels wide (and gy * strip_rows rows high
    for sliding-private: geometry.grid); one past
    GL_MAX_COMPUTE_WORK_GROUP_COUNT is a skip (GL would run nothing and only flag GL_INVALID_VALUE)."""
    bx, by = grid(cell, gx, gy, items)
    max_x, max_y = info.max_dispatch[0], info.max_dispatch[1]
    if bx > max_x or by > max_y:
        raise Skip(f"a {bx} x {by} dispatch exceeds GL_MAX_COMPUTE_WORK_GROUP_COUNT "
                   f"({max_x} x {max_y})")
    return bx, by


def _weight_values(cell: Cell, inputs: dict) -> np.ndarray:
    """The floats WEIGHT(k) reads: the taps, or linear-sampling's interleaved (offset, weight)."""
    if not WORKLOAD.trait(cell, "linear"):
        return inputs["weights"]
    if cell.p["data"] == "integer":
        raise Skip("linear-sampling rounds tap positions in the filter: the exact integer case does not apply")
    return merged_taps(inputs["weights64"]).astype(np.float32).reshape(-1)


def _weights(device, cell: Cell, weights: np.ndarray) -> Callable[[], None]:
    """Upload the weights where WEIGHTS_MODE reads them; return what binds them before a pass."""
    return device.bind_table(weights, cell.p["weights"], WEIGHTS_SSBO, WEIGHTS_UBO)




def _intermediate(device, cell: Cell, image: np.ndarray) -> Any:
    """The row pass's output, float32 with the image's channels: a buffer, a texture the column
    pass samples, or nothing."""
    side, channels = image.shape[0], CHANNELS[cell.p.get("pixel", "r32f")]
    if WORKLOAD.trait(cell, "image"):
        return _texture(device, side, channels, "f4", WORKLOAD.trait(cell, "linear"))
    single_pass = len(PASSES[cell.variant]) == 1  # direct-2d, fused-local, sliding-private
    return None if single_pass else device.empty((side, side, channels), np.float32)


def _texture(device, side: int, channels: int, dtype: str, linear: bool = False) -> Any:
    """A side x side texture (f4: GL_R32F / GL_RGBA32F; f1: GL_RGBA8, sampled normalised) with
    CLAMP_TO_EDGE, sampled NEAREST (as blur.cl's sampler) or LINEAR (linear-sampling)."""
    import moderngl  # the GL backend's optional extra: imported only once a texture is made

    tex = device.ctx.texture((side, side), channels, dtype=dtype)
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
        if WORKLOAD.trait(cell, "image"):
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
    """The source image as a sampled texture (GL_R32F, GL_RGBA32F or GL_RGBA8 after its storage),
    uploaded by glTexSubImage2D (the only host strategy a texture has here: persistent mappings
    back buffers, not textures)."""

    def __init__(self, device, host: np.ndarray, linear: bool = False):
        self.device, self.host = device, np.ascontiguousarray(host)
        channels = 1 if host.ndim == 2 else host.shape[2]
        dtype = "f1" if host.dtype == np.uint8 else "f4"
        self.arg = _texture(device, host.shape[0], channels, dtype, linear)
        self.upload()
        device.synchronize()

    def upload(self) -> None:
        self.arg.write(self.host)


IMPLEMENTATIONS = {name: setup for name in PASSES}
UNSUPPORTED: dict[str, str] = {}
