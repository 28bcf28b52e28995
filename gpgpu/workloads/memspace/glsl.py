"""memspace in GLSL compute (kernels/memspace/memspace.comp): one shader entry per variant,
selected by a KERNEL_* define. GLSL has no constant address space: table=constant is a uniform
block (std140, the table as vec4s), against a storage buffer for table=global. image-2d reads an
R32F texture by texelFetch, buffer-2d the same texels from a storage buffer."""

from __future__ import annotations

from typing import Any

import numpy as np

from gpgpu.backends import occupancy
from gpgpu.errors import Skip
from gpgpu.workloads.common import require_local_size
from gpgpu.workloads.memspace import geometry
from gpgpu.workloads.memspace.geometry import TABLE_SIZE, TILE, plan
from gpgpu.workloads.spec import Cell, Launch

KERNEL_FILE = "memspace/memspace.comp"
ENTRIES = {"global-coalesced": "KERNEL_COALESCED", "global-strided": "KERNEL_STRIDED",
           "global-random": "KERNEL_RANDOM", "local-banks": "KERNEL_LOCAL_BANKS",
           "table-broadcast": "KERNEL_BROADCAST", "table-divergent": "KERNEL_DIVERGENT",
           "private-array": "KERNEL_PRIVATE", "image-2d": "KERNEL_IMAGE_2D", "buffer-2d": "KERNEL_BUFFER_2D"}
X, PERM, SUMS, TABLE_SSBO, X_FLOATS = 0, 1, 2, 3, 4  # storage-buffer bindings in memspace.comp
TABLE_UBO, TEXTURE_UNIT = 0, 0


def setup(cell: Cell, device, inputs: dict) -> Launch:
    """Build, allocate, upload and poison; return the launch (nothing here is timed)."""
    if cell.variant in ("image-2d", "buffer-2d"):
        return _setup_2d(cell, device, inputs)
    info, pl = device.info, plan(cell)
    geometry.require_vector_width(cell, (1, 4), "GLSL vectors have at most 4 components")
    require_local_size(pl.local_size, info.max_work_group_size, "GL_MAX_COMPUTE_WORK_GROUP_INVOCATIONS")
    require_local_size(pl.local_size, info.max_work_item_sizes[0], "GL_MAX_COMPUTE_WORK_GROUP_SIZE.x")
    device.require_loop(_loop_iterations(cell, pl), "the per-work-item read loop")
    shared = 4 * TILE if cell.variant == "local-banks" else 0
    program = device.build(KERNEL_FILE, {**geometry.defines(cell), ENTRIES[cell.variant]: 1}, shared)
    grid = device.grid(pl.groups)  # a launch the device cannot take is a skip, here
    bind = _bind_inputs(cell, device, inputs)
    count = geometry.outputs(cell)
    sums = _poisoned(device, count)
    uniforms = {"n": cell.p["n"], "rows": max(pl.rows, 1)}

    def run() -> None:
        device.make_current()  # the binds act on the current context
        bind()
        program.dispatch(pl.groups, {SUMS: sums}, **uniforms)

    report = device.kernel_report(program)
    return Launch(
        run=run,
        outputs=lambda: {"sums": device.download(sums, (count,), np.float32)},
        own_traffic=geometry.own_traffic(cell),
        occupancy=occupancy.describe(info, pl.local_size, None, shared,
                                     **{k: v for k, v in report.items() if k != "shared_bytes"}),
        launch_shape=geometry.launch_shape(cell, **pl.launch_shape(), dispatch=list(grid), **_space(cell)),
    )


def _loop_iterations(cell: Cell, pl: geometry.Plan) -> int:
    """Loop trips of one invocation, as llvmpipe counts them (nested and sequential loops together)."""
    if cell.variant == "local-banks":
        return pl.items + TILE // pl.local_size + 1
    if cell.variant == "private-array":
        return pl.items + cell.p["array_size"]
    return pl.items


def _bind_inputs(cell: Cell, device, inputs: dict):
    """Upload the variant's inputs; return what binds them before a dispatch."""
    if cell.variant in geometry.WALK_VARIANTS:
        x = device.input_buffer(inputs["x"], "copy")
        perm = device.input_buffer(inputs["perm"], "copy") if cell.variant == "global-random" else x

        def bind() -> None:
            x.arg.bind_to_storage_buffer(X)
            x.arg.bind_to_storage_buffer(X_FLOATS)
            perm.arg.bind_to_storage_buffer(PERM)

        return bind
    if cell.variant == "local-banks":
        return device.bind_table(inputs["table"], "global", TABLE_SSBO, TABLE_UBO)
    mode = cell.p.get("table", "global")  # private-array fills its array from the global table
    return device.bind_table(inputs["table"][:TABLE_SIZE], mode, TABLE_SSBO, TABLE_UBO)


def _space(cell: Cell) -> dict[str, str]:
    if "table" not in cell.p:
        return {}
    return {"table_space": "uniform block (std140)" if cell.p["table"] == "constant" else "storage buffer"}


def _poisoned(device, count: int) -> Any:
    sums = device.empty(count, np.float32)
    device.fill(sums, np.nan, count)  # a sum the shader does not write fails the check
    return sums


def _setup_2d(cell: Cell, device, inputs: dict) -> Launch:
    info, im = device.info, geometry.image(cell)
    gx, gy = geometry.group_2d(cell, info.max_work_group_size, info.max_work_item_sizes)
    device.require_loop(im.items, "the column walk")
    bx, by = im.groups(gx, gy)
    if bx > info.max_dispatch[0] or by > info.max_dispatch[1]:
        raise Skip(f"a {bx} x {by} dispatch exceeds GL_MAX_COMPUTE_WORK_GROUP_COUNT "
                   f"({info.max_dispatch[0]} x {info.max_dispatch[1]})")
    program = device.build(KERNEL_FILE, {**geometry.defines(cell), ENTRIES[cell.variant]: 1}, 0)
    pixels = geometry.padded_image(inputs["x"], im)
    source = _texture(device, pixels) if cell.variant == "image-2d" else device.input_buffer(pixels, "copy").arg
    count = geometry.outputs(cell)
    sums = _poisoned(device, count)

    def run() -> None:
        device.make_current()
        if cell.variant == "image-2d":
            source.use(TEXTURE_UNIT)
        else:
            source.bind_to_storage_buffer(X)
        sums.bind_to_storage_buffer(SUMS)
        program.set_uniforms(width=im.width, rows=im.rows)  # programs are cached across sizes
        program.run_groups(bx, by)

    report = device.kernel_report(program)
    return Launch(
        run=run,
        outputs=lambda: {"sums": device.download(sums, (count,), np.float32)},
        own_traffic=geometry.own_traffic(cell),
        occupancy=occupancy.describe(info, gx * gy, None, 0,
                                     **{k: v for k, v in report.items() if k != "shared_bytes"}),
        launch_shape={"global_size": [bx * gx, by * gy], "local_size": [gx, gy], "dispatch": [bx, by],
                      "image": [im.width, im.rows], "items_per_thread": im.items,
                      **({"texture": "GL_R32F, texelFetch"} if cell.variant == "image-2d" else {})},
    )


def _texture(device, pixels: np.ndarray) -> Any:
    """An R32F texture of the rows x width texels, NEAREST, no mipmaps (uploaded once: untimed)."""
    import moderngl  # the GL backend's optional extra: imported only once a texture is made

    rows, width = pixels.shape
    limit = device.ctx.info.get("GL_MAX_TEXTURE_SIZE")
    if limit and max(rows, width) > limit:
        raise Skip(f"a {width} x {rows} texture exceeds GL_MAX_TEXTURE_SIZE ({limit})")
    device.make_current()
    tex = device.ctx.texture((width, rows), 1, np.ascontiguousarray(pixels).tobytes(), dtype="f4")
    tex.filter = (moderngl.NEAREST, moderngl.NEAREST)
    tex.repeat_x = tex.repeat_y = False
    return tex


IMPLEMENTATIONS = {name: setup for name in ENTRIES}
UNSUPPORTED: dict[str, str] = {}
