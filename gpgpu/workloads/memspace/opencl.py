"""memspace in OpenCL C (kernels/memspace/memspace.cl): global walks, __local banks, __constant
against __global tables, image2d_t against a buffer, private arrays (with the build's spill
report: NVIDIA's -cl-nv-verbose ptxas lines, PoCL's CL_KERNEL_PRIVATE_MEM_SIZE)."""

from __future__ import annotations

import re
from typing import Any

import numpy as np

from gpgpu.backends import kernelsrc, occupancy
from gpgpu.errors import Skip
from gpgpu.workloads.common import require_local_size
from gpgpu.workloads.memspace import geometry
from gpgpu.workloads.memspace.geometry import TABLE_SIZE, plan
from gpgpu.workloads.spec import Cell, Launch

KERNEL_FILE = "memspace/memspace.cl"
KERNELS = {"global-coalesced": "read_coalesced", "global-strided": "read_strided",
           "global-random": "read_random", "local-banks": "read_local_banks",
           "table-broadcast": "read_broadcast", "table-divergent": "read_divergent",
           "private-array": "read_private", "image-2d": "read_image_2d", "buffer-2d": "read_buffer_2d"}
# ptxas -v lines that say where private data went (registers, stack frame, spill stores / loads)
SPILL_LINE = re.compile(r"spill|stack frame|registers|lmem|cmem", re.I)


def setup(cell: Cell, device, inputs: dict) -> Launch:
    """Build, allocate, upload and poison; return the launch (nothing here is timed)."""
    if cell.variant in ("image-2d", "buffer-2d"):
        return _setup_2d(cell, device, inputs)
    info, pl = device.info, plan(cell)
    geometry.require_vector_width(cell, (1, 4, 8, 16), "OpenCL C loads float, float4, float8 or float16")
    require_local_size(pl.local_size, info.max_work_group_size, "the device's max work-group size")
    name = KERNELS[cell.variant]
    built = device.build(KERNEL_FILE, geometry.defines(cell))
    kernel, report = built.kernel(name), device.kernel_report(built, name)
    require_local_size(pl.local_size, report["max_work_group_size"], "this kernel's work-group limit")
    held = _inputs(cell, device, inputs)  # kept alive by the closure: the kernel reads them
    count = geometry.outputs(cell)
    sums = _poisoned(device, count)
    args = (*[h.arg for h in held], sums, *_scalars(cell, pl))
    q = device.queue
    run = lambda: kernel(q, (pl.global_size,), (pl.local_size,), *args)  # noqa: E731
    extra = {"build_report": _build_report(device, built, name, report)} if cell.variant == "private-array" else {}
    return Launch(
        run=run,
        outputs=lambda: {"sums": device.download(sums, (count,), np.float32)},
        own_traffic=geometry.own_traffic(cell),
        occupancy=occupancy.describe(info, pl.local_size, report.get("registers"), report["local_mem_bytes"],
                                     kernel=name, private_mem_bytes=report["private_mem_bytes"]),
        launch_shape=geometry.launch_shape(cell, **pl.launch_shape(), **_space(cell), **extra),
    )


def _inputs(cell: Cell, device, inputs: dict) -> list:
    """The kernel's input buffers, in argument order."""
    if cell.variant == "global-random":
        return [device.input_buffer(inputs["x"], "copy"), device.input_buffer(inputs["perm"], "copy")]
    if cell.variant == "global-coalesced":  # whole vectors, and the same buffer as floats (the tail)
        x = device.input_buffer(inputs["x"], "copy")
        return [x, x]
    if cell.variant == "global-strided":
        return [device.input_buffer(inputs["x"], "copy")]
    if cell.variant == "local-banks":
        return [device.input_buffer(inputs["table"], "copy")]
    return [device.input_buffer(inputs["table"][:TABLE_SIZE], "copy")]


def _scalars(cell: Cell, pl: geometry.Plan) -> tuple:
    n = np.uint32(cell.p["n"])
    return (n, np.uint32(pl.rows)) if cell.variant == "global-strided" else (n,)


def _space(cell: Cell) -> dict[str, str]:
    if "table" not in cell.p:
        return {}
    return {"table_space": "__constant" if cell.p["table"] == "constant" else "__global"}


def _poisoned(device, count: int) -> Any:
    sums = device.empty(count, np.float32)
    device.fill(sums, np.nan, count)  # a sum the kernel does not write fails the check
    return sums


def _build_report(device, built, name: str, report: dict) -> dict[str, Any]:
    """Where the private array went: CL_KERNEL_PRIVATE_MEM_SIZE, and the build log's lines about
    registers, stack and spills. A build from the binary cache kept no log: on NVIDIA the source
    is compiled again (untimed) with the same options, for its ptxas lines."""
    log, source = "", "build log"
    if not built.from_cache:
        log = built.program.get_build_info(device.dev, device.cl.program_build_info.LOG) or ""
    elif device.is_nvidia:
        fresh = device.cl.Program(device.ctx, kernelsrc.read(KERNEL_FILE)).build(options=built.options,
                                                                                  cache_dir=False)
        log, source = fresh.get_build_info(device.dev, device.cl.program_build_info.LOG) or "", "rebuilt for its log"
    else:
        source = "binary cache (no build log kept)"
    lines = [line.strip() for line in _kernel_lines(log, name) if SPILL_LINE.search(line)]
    return {"private_mem_bytes": report["private_mem_bytes"], "log_lines": lines, "log_source": source,
            **({"registers": report["registers"]} if "registers" in report else {})}


def _kernel_lines(log: str, name: str) -> list[str]:
    """The log's lines about one kernel: ptxas prints each entry function's lines after
    "Compiling entry function 'name'"; a log without such headers is taken whole."""
    lines = log.splitlines()
    if not any("Compiling entry function" in line for line in lines):
        return lines
    mine, inside = [], False
    for line in lines:
        if "Compiling entry function" in line:
            inside = f"'{name}'" in line
        elif inside:
            mine.append(line)
    return mine


def _setup_2d(cell: Cell, device, inputs: dict) -> Launch:
    info, im = device.info, geometry.image(cell)
    gx, gy = geometry.group_2d(cell, info.max_work_group_size, info.max_work_item_sizes)
    name = KERNELS[cell.variant]
    built = device.build(KERNEL_FILE, geometry.defines(cell))
    kernel, report = built.kernel(name), device.kernel_report(built, name)
    require_local_size(gx * gy, report["max_work_group_size"], "this kernel's work-group limit")
    pixels = geometry.padded_image(inputs["x"], im)
    source = _image(device, pixels) if cell.variant == "image-2d" else device.input_buffer(pixels, "copy").arg
    count = geometry.outputs(cell)
    sums = _poisoned(device, count)
    bx, by = im.groups(gx, gy)
    global_size, q = (bx * gx, by * gy), device.queue
    args = (source, sums, np.uint32(im.width), np.uint32(im.rows))
    run = lambda: kernel(q, global_size, (gx, gy), *args)  # noqa: E731
    return Launch(
        run=run,
        outputs=lambda: {"sums": device.download(sums, (count,), np.float32)},
        own_traffic=geometry.own_traffic(cell),
        occupancy=occupancy.describe(info, gx * gy, report.get("registers"), report["local_mem_bytes"], kernel=name),
        launch_shape={"global_size": list(global_size), "local_size": [gx, gy], "image": [im.width, im.rows],
                      "items_per_thread": im.items,
                      **({"sampler": "unnormalised, clamp to edge, nearest"} if cell.variant == "image-2d" else {})},
    )


def _image(device, pixels: np.ndarray) -> Any:
    """An r32f image2d_t holding the rows x width texels (uploaded once: untimed)."""
    cl, info = device.cl, device.info
    if not info.features.get("images"):
        raise Skip(f"{info.name} has no image support")
    rows, width = pixels.shape
    limits = (device.dev.image2d_max_width, device.dev.image2d_max_height)
    if width > limits[0] or rows > limits[1]:
        raise Skip(f"a {width} x {rows} image exceeds the device's image2d limits {limits[0]} x {limits[1]}")
    fmt = cl.ImageFormat(cl.channel_order.R, cl.channel_type.FLOAT)
    image = cl.create_image(device.ctx, cl.mem_flags.READ_ONLY, fmt, shape=(width, rows))
    cl.enqueue_copy(device.queue, image, np.ascontiguousarray(pixels), origin=(0, 0), region=(width, rows),
                    is_blocking=True)
    return image


IMPLEMENTATIONS = {name: setup for name in KERNELS}
UNSUPPORTED: dict[str, str] = {}
