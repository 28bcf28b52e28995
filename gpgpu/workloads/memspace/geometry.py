"""Launch geometry, defines, traffic and the exact expected sums every memspace implementation
shares, so the three languages do the same reads (see the spec's docstring for the patterns)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from gpgpu.errors import Skip
from gpgpu.workloads.common import parse_group
from gpgpu.workloads.spec import Cell, Traffic

TILE = 1024  # local-banks: floats of the shared tile (>= 32 x 32: stride 32 is 32-way on 32 banks)
TABLE_SIZE = 256  # table-* and private-array: floats of the table (1 KiB: a UBO, a CUDA parameter)
WALK_VARIANTS = ("global-coalesced", "global-strided", "global-random")  # positions over a buffer


@dataclass(frozen=True)
class Plan:
    """A 1-D launch: `groups` work-groups of `local_size`, `items` reads per work-item over
    `positions` positions (global walks) or n reads (on-chip); `rows` is m of the strided walk."""

    local_size: int
    groups: int
    items: int
    positions: int
    rows: int = 0

    @property
    def global_size(self) -> int:
        return self.groups * self.local_size

    def launch_shape(self) -> dict:
        return {"global_size": self.global_size, "local_size": self.local_size, "groups": self.groups,
                "items_per_thread": self.items, "positions": self.positions}


def strided_rows(n: int, stride: int) -> int:
    """m of the strided walk: position p = q m + r reads element r * stride + q."""
    return math.ceil(n / stride)


def plan(cell: Cell) -> Plan:
    p = cell.p
    n, items, ls = p["n"], p["items_per_thread"], p.get("local_size", 1)
    positions, rows = n, 0
    if cell.variant == "global-coalesced":
        positions = n // p["vector_width"]  # whole vectors; work-item 0 adds the rest
    if cell.variant == "global-strided":
        rows = strided_rows(n, p["stride"])
        positions = rows * p["stride"]
    work_items = math.ceil(positions / items)
    return Plan(ls, max(1, math.ceil(work_items / ls)), items, positions, rows)


@dataclass(frozen=True)
class Image:
    """The n-texel image of image-2d / buffer-2d: `width` a power of two >= sqrt(n), `rows`
    rows (the last zero-padded), each work-item summing `items` texels down one column."""

    width: int
    rows: int
    items: int

    @property
    def row_blocks(self) -> int:
        return math.ceil(self.rows / self.items)

    @property
    def texels(self) -> int:
        return self.width * self.rows

    def groups(self, gx: int, gy: int) -> tuple[int, int]:
        return math.ceil(self.width / gx), math.ceil(self.row_blocks / gy)


def image(cell: Cell) -> Image:
    n = cell.p["n"]
    width = 1 << max(0, math.ceil(math.log2(max(1, math.isqrt(n - 1) + 1))))
    return Image(width, math.ceil(n / width), cell.p["items_per_thread"])


def padded_image(x: np.ndarray, im: Image) -> np.ndarray:
    """x as rows x width, the tail zero-filled (the same data for the buffer and the image)."""
    out = np.zeros(im.texels, np.float32)
    out[: x.size] = x
    return out.reshape(im.rows, im.width)


def group_2d(cell: Cell, max_group: int | None, max_sizes: list[int] | None) -> tuple[int, int]:
    gx, gy = parse_group(cell.p["group"])
    if max_group is not None and gx * gy > max_group:
        raise Skip(f"group={cell.p['group']} ({gx * gy} work-items) exceeds the device's max work-group size "
                   f"({max_group})")
    if max_sizes and (gx > max_sizes[0] or gy > max_sizes[1]):
        raise Skip(f"group={cell.p['group']} exceeds the per-dimension limits {max_sizes[:2]}")
    return gx, gy


def defines(cell: Cell) -> dict[str, object]:
    """What the kernels take at compile time (OpenCL -D, GLSL #define); runtime sizes are arguments.
    Every define is given, a neutral value where the variant has no such axis, so the OpenCL
    cells of one launch shape share one program build (memspace.cl holds every kernel)."""
    p = cell.p
    gx, gy = parse_group(p["group"]) if "group" in p else (1, 1)
    return {"ITEMS": p["items_per_thread"], "TILE": TILE, "TABLE_SIZE": TABLE_SIZE,
            "LOCAL_SIZE": p.get("local_size", 1), "CONTIGUOUS": int(p.get("walk") == "contiguous"),
            "STRIDE": p.get("stride", 1), "BANK_STRIDE": p.get("bank_stride", 1),
            "TABLE_CONSTANT": int(p.get("table") == "constant"), "ARRAY_SIZE": p.get("array_size", 1),
            "VECTOR_WIDTH": p.get("vector_width", 1), "GROUP_X": gx, "GROUP_Y": gy}


def outputs(cell: Cell) -> int:
    """Sums a launch writes: one per work-item of the padded grid (the 2-D walks: one per column
    and row block; the library: one per chunk of items_per_thread)."""
    if cell.variant.startswith("library"):
        return math.ceil(cell.p["n"] / cell.p["items_per_thread"])
    if cell.variant in ("image-2d", "buffer-2d"):
        im = image(cell)
        return im.row_blocks * im.width
    return plan(cell).global_size


def traffic(cell: Cell) -> Traffic:
    """Compulsory: the n reads (4 bytes; random and library-gather read a 4-byte index too; the
    2-D walks read the padded image) and one 4-byte sum per work-item; judged against `read`."""
    n = cell.p["n"]
    written = 4 * outputs(cell)
    if cell.variant in ("image-2d", "buffer-2d"):
        return Traffic(4 * image(cell).texels, written, image(cell).texels)
    indexed = cell.variant in ("global-random", "library-gather")
    return Traffic(4 * n * (2 if indexed else 1), written, n)


def working_set_bytes(cell: Cell) -> int | None:
    """Bytes the reads of an on-chip variant keep live (None: the compulsory traffic says it): the
    readout judges a cell against the read roof at its working set."""
    if cell.variant == "local-banks":
        return 4 * TILE
    if cell.variant in ("table-broadcast", "table-divergent"):
        return 4 * TABLE_SIZE
    if cell.variant == "private-array":
        return 4 * cell.p["array_size"] * cell.p["local_size"]  # one work-group's arrays
    return None


def own_traffic(cell: Cell) -> Traffic:
    """Everything a launch moves: compulsory traffic plus the global reads that set the on-chip
    reads up (the tile each work-group stages, the table each work-item's private array copies)."""
    base = traffic(cell)
    if cell.variant == "local-banks":
        return Traffic(base.bytes_read + 4 * TILE * plan(cell).groups, base.bytes_written, base.flops)
    if cell.variant == "private-array":
        fill = 4 * cell.p["array_size"] * plan(cell).global_size
        return Traffic(base.bytes_read + fill, base.bytes_written, base.flops)
    if cell.variant == "library-gather":  # the gathered temporary, written then read
        return Traffic(base.bytes_read + 4 * cell.p["n"], base.bytes_written + 4 * cell.p["n"], base.flops)
    return base


def launch_shape(cell: Cell, **extra) -> dict:
    """What every implementation stores about its launch, plus its own `extra`."""
    shape = dict(extra)
    ws = working_set_bytes(cell)
    if ws is not None:
        shape["working_set_bytes"] = ws
    return shape


# ---- expected sums (float64, exact: integer values) -----------------------------------------
def expected_sums(cell: Cell, inputs: dict) -> np.ndarray:
    """Each work-item's sum, in output order, from the read pattern the cell defines."""
    if cell.variant.startswith("library"):
        values = inputs["x"][inputs["perm"]] if cell.variant == "library-gather" else inputs["x"]
        return _chunk_sums(values, cell.p["items_per_thread"], outputs(cell))
    if cell.variant in ("image-2d", "buffer-2d"):
        return _column_sums(inputs["x"], image(cell))
    if cell.variant in WALK_VARIANTS:
        return _walk_sums(cell, inputs)
    return _table_sums(cell, inputs["table"])


def _position_values(cell: Cell, inputs: dict) -> np.ndarray:
    """The value each position of a global walk reads (0 where a padded position reads none)."""
    x = inputs["x"]
    if cell.variant == "global-random":
        return x[inputs["perm"]]
    if cell.variant == "global-strided":
        pl, stride = plan(cell), cell.p["stride"]
        padded = np.zeros(pl.positions, np.float32)
        padded[: x.size] = x
        # p = q m + r reads element r * stride + q: as an (m, stride) array, position order is its transpose
        return np.ascontiguousarray(padded.reshape(pl.rows, stride).T).reshape(-1)
    width = cell.p["vector_width"]
    if width == 1:
        return x
    return x[: x.size - x.size % width].reshape(-1, width).sum(axis=1, dtype=np.float64)


def _walk_sums(cell: Cell, inputs: dict) -> np.ndarray:
    pl = plan(cell)
    reads = _position_values(cell, inputs)
    values = np.zeros(pl.global_size * pl.items, reads.dtype)
    values[: reads.size] = reads
    if cell.p["walk"] == "contiguous":  # work-item g owns positions g * items .. + items
        sums = values.reshape(pl.global_size, pl.items).sum(axis=1, dtype=np.float64)
    else:
        sums = values.reshape(pl.items, pl.global_size).sum(axis=0, dtype=np.float64)  # p = k G + g
    if cell.variant == "global-coalesced":  # the elements past the last whole vector
        sums[0] += float(inputs["x"][pl.positions * cell.p["vector_width"]:].sum(dtype=np.float64))
    return sums


def _chunk_sums(values: np.ndarray, items: int, count: int) -> np.ndarray:
    padded = np.zeros(count * items, np.float32)
    padded[: values.size] = values
    return padded.reshape(count, items).sum(axis=1, dtype=np.float64)


def _column_sums(x: np.ndarray, im: Image) -> np.ndarray:
    rows = np.zeros((im.row_blocks * im.items, im.width), np.float32)
    rows[: im.rows] = padded_image(x, im)
    return rows.reshape(im.row_blocks, im.items, im.width).sum(axis=1, dtype=np.float64).reshape(-1)


def read_counts(n: int, pl: Plan) -> np.ndarray:
    """Reads of each work-item of an on-chip variant: items, fewer for the last, 0 past n."""
    starts = np.arange(pl.global_size, dtype=np.int64) * pl.items
    return np.clip(n - starts, 0, pl.items)


def window_sums(table: np.ndarray, start: np.ndarray, length: np.ndarray) -> np.ndarray:
    """sum of table[(start + k) mod size] for k < length, per element (cyclic prefix sums)."""
    size = table.size
    prefix = np.concatenate([[0.0], np.cumsum(np.concatenate([table, table]), dtype=np.float64)])
    first = np.asarray(start, np.int64) % size
    full, rest = np.divmod(np.asarray(length, np.int64), size)
    return full * float(table.sum(dtype=np.float64)) + prefix[first + rest] - prefix[first]


def _table_sums(cell: Cell, tile: np.ndarray) -> np.ndarray:
    p, pl = cell.p, plan(cell)
    gid = np.arange(pl.global_size, dtype=np.int64)
    count = read_counts(p["n"], pl)
    table = tile[:TABLE_SIZE]
    if cell.variant == "local-banks":
        return window_sums(tile, (gid % pl.local_size) * p["bank_stride"], count)
    if cell.variant == "table-broadcast":
        return window_sums(table, np.zeros_like(gid), count)
    if cell.variant == "table-divergent":
        return window_sums(table, gid, count)
    return _private_sums(table, gid, count, p["array_size"])


def _private_sums(table: np.ndarray, gid: np.ndarray, count: np.ndarray, size: int) -> np.ndarray:
    """arr[j] = table[(gid + j) mod TABLE_SIZE] for j < size, read at (gid + k) mod size for
    k < count: whole laps of the array, then the part lap from gid mod size (wrapping once)."""
    laps, rest = np.divmod(count, size)
    first = gid % size
    head = np.minimum(rest, size - first)  # from `first` up to the end of the array
    return (laps * window_sums(table, gid, np.full_like(gid, size))
            + window_sums(table, gid + first, head) + window_sums(table, gid, rest - head))


def require_vector_width(cell: Cell, supported: tuple[int, ...], reason: str) -> None:
    width = cell.p.get("vector_width", 1)
    if width not in supported:
        raise Skip(f"vector_width={width}: {reason}")
