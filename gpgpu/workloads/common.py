"""Pieces more than one workload uses: the host-memory axis, launch-size limits, 2-D work-group
shapes and the grid that covers an image. A workload imports these, never another workload."""

from __future__ import annotations

import math

import numpy as np

from gpgpu.backends.base import HOST_MEMORY_STRATEGIES
from gpgpu.errors import Skip
from gpgpu.workloads.axes import Axis

HOST_MEMORY = "host_memory"  # the harness's own axis: checked before setup, end-to-end timed

# Work-group shapes, width x height, a 2-D `group` axis may take.
GROUP_SHAPES = ("8x8", "16x16", "32x8", "64x4", "256x1", "16x8", "32x4", "32x32", "1x1", "8x1", "16x1",
                "32x1", "64x1", "128x1")


def host_memory_axis() -> Axis:
    """The host-memory strategy of a workload's inputs; the harness skips a strategy the device
    lacks (with the device's reason) before setup runs."""
    return Axis(HOST_MEMORY, "str", ("copy",), choices=HOST_MEMORY_STRATEGIES, role="memory",
                help="how inputs reach the device: copy, pinned staging, mapped, zero-copy, SVM")


def group_axis(default: str = "16x16", shapes: tuple[str, ...] = GROUP_SHAPES) -> Axis:
    return Axis("group", "str", (default,), choices=shapes, role="launch", help="work-group shape, width x height")


def require_local_size(local_size: int, limit: int | None, what: str) -> None:
    """A launch size the kernel cannot take is a skip with the reason, not a failure."""
    if limit is not None and local_size > limit:
        raise Skip(f"local_size={local_size} exceeds {what} ({limit})")


def parse_group(text: str) -> tuple[int, int]:
    """"32x8" -> (32, 8)."""
    gx, gy = text.split("x")
    return int(gx), int(gy)


def group_shape(group: str, max_group: int | None, max_sizes: list[int] | None) -> tuple[int, int]:
    """The (width, height) of a `group` value, or a Skip when the device cannot launch it."""
    gx, gy = parse_group(group)
    if max_group is not None and gx * gy > max_group:
        raise Skip(f"group={group} ({gx * gy} work-items) exceeds the device's max work-group size ({max_group})")
    if max_sizes and (gx > max_sizes[0] or gy > max_sizes[1]):
        raise Skip(f"group={group} exceeds the per-dimension limits {max_sizes[:2]}")
    return gx, gy


def grid_2d(width: int, height: int, gx: int, gy: int, items_x: int = 1, rows_y: int = 1) -> tuple[int, int]:
    """Work-groups along x and y covering a width x height image when each work-item writes
    `items_x` pixels along x and `rows_y` rows along y (edge groups are partly idle)."""
    return math.ceil(math.ceil(width / items_x) / gx), math.ceil(math.ceil(height / rows_y) / gy)


def unavailable_host_memory(params: dict, host_memory: dict[str, str | None]) -> str | None:
    """The device's reason it lacks the cell's host-memory strategy (None: it has it)."""
    strategy = params.get(HOST_MEMORY)
    if strategy is None:
        return None
    reason = host_memory.get(strategy, f"unknown host-memory strategy {strategy!r}")
    return f"host_memory={strategy}: {reason}" if reason else None



def aligned_empty(n: int, dtype, alignment: int = 4096) -> np.ndarray:
    """An uninitialised 1-D array whose data starts on an `alignment`-byte boundary: a device that
    reads host memory in place (zero-copy) may load it with aligned 64-byte vectors."""
    itemsize = np.dtype(dtype).itemsize
    raw = np.empty(n * itemsize + alignment, np.uint8)
    start = -raw.ctypes.data % alignment
    return raw[start:start + n * itemsize].view(dtype)
