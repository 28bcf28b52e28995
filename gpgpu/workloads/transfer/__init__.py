"""`transfer`: host <-> device data movement, the transfer matrix (issue 16, parts 2-4).

Variants:
    bandwidth  one transfer of `bytes` in one `direction` by one host `strategy`, `blocking` or not
    unified    unified memory's first touch and migration (OpenCL fine-grain SVM, CUDA managed
               memory through Warp): `touch` = first-touch-host, first-touch-device, migrate-back
    overlap    upload, kernel, download of `bytes` in `chunks`, `schedule` = serial (one in-order
               queue) or overlapped (several queues / an out-of-order queue / Warp streams / GL fences)
    library    the host's own memcpy (np.copyto) and CuPy's copies (pageable and pinned)

The data is uint32 words w(i) = (i * 2654435761) ^ seed (a bijection of i: a shifted, dropped or
repeated word shows). Upload is checked by downloading what arrived; download by filling the
device buffer with the pattern on the device (a kernel) and comparing on the host; both must be
bit-exact. Host buffers are 4096-byte aligned (common.aligned_empty).

Traffic: a transfer reads `bytes` from its source and writes `bytes` to its destination, judged
against the `copy` ceiling (which counts both ways, as a memcpy moves them); the payload rate
(bytes / time, what a link's figure means) is half the cell's GB/s and is what the cap compares.
Every bandwidth cell carries its physical cap (shared/caps.py: PCIe for a discrete GPU, host memcpy for a
CPU device) and a cell whose payload rate is above it is flagged `zero_copy` (no data moved: the
memory is shared) rather than read as a bandwidth: launch_shape["zero_copy"], curves.py.

blocking=yes: the API's blocking call (returns once the data is in place); blocking=no: the
non-blocking enqueue, then a wait; both timed as a whole from before the call to the end of the
transfer. The device time is the same; what differs is whether the host thread is free meanwhile
(what `overlap` exploits), plus the enqueue and wait's own overhead.
"""

from __future__ import annotations

import math

import numpy as np

from gpgpu.workloads.axes import Axis
from gpgpu.workloads.common import aligned_empty
from gpgpu.workloads.spec import Cell, Check, Readout, Traffic, Variant, Work, Workload

KIB, MIB, GIB = 2**10, 2**20, 2**30
PATTERN_MULTIPLIER = np.uint32(2654435761)
MIX_MULTIPLIER, MIX_INCREMENT = np.uint32(747796405), np.uint32(2891336453)
PATTERN_CHUNK = 2**22  # words computed at a time: a 1 GiB pattern without a 1 GiB temporary

DIRECTIONS = ("upload", "download")
STRATEGIES = ("pageable", "pinned", "mapped", "zero-copy", "svm-coarse", "svm-fine", "persistent")
TOUCHES = ("first-touch-host", "first-touch-device", "migrate-back")
SCHEDULES = ("serial", "overlapped", "out-of-order")

AXES = [
    Axis("bytes", "count", (MIB,), minimum=4, maximum=GIB, help="bytes moved (a whole number of 4-byte words)"),
    Axis("direction", "str", ("upload",), choices=DIRECTIONS,
         help="upload: host -> device; download: device -> host"),
    Axis("strategy", "str", ("pageable",), choices=STRATEGIES, role="memory",
         help="pageable: ordinary host memory; pinned: page-locked host memory; mapped: map, memcpy, unmap "
              "each transfer; zero-copy: the device uses the host array itself; svm-coarse / svm-fine: "
              "OpenCL shared virtual memory; persistent: a GL buffer-storage mapping, persistent and coherent"),
    Axis("blocking", "str", ("yes",), choices=("yes", "no"), role="memory",
         help="yes: the blocking call; no: the non-blocking enqueue then a wait (timed as a whole)"),
    Axis("touch", "str", ("first-touch-host",), choices=TOUCHES, role="memory",
         help="first-touch-host: the host writes fresh unified memory; first-touch-device: a kernel "
              "does; migrate-back: the host reads what a kernel wrote"),
    Axis("schedule", "str", ("serial",), choices=SCHEDULES, role="memory",
         help="serial: upload, kernel, download of each chunk on one in-order queue; overlapped: one "
              "queue / stream per stage (GL: fences); out-of-order: one out-of-order OpenCL queue"),
    Axis("chunks", "int", (4,), minimum=1, maximum=64, role="launch",
         help="pieces the overlap pipeline cuts `bytes` into"),
]

VARIANTS = [
    Variant("bandwidth", "one transfer in one direction by one host strategy", ("direction", "strategy", "blocking")),
    Variant("unified", "unified memory: first touch on the host or the device, migration back to the host",
            ("touch",), traits=frozenset({"unified"})),
    Variant("overlap", "upload, kernel and download of chunks, serial or overlapped across queues",
            ("schedule", "chunks"), traits=frozenset({"overlap"})),
    Variant("library", "the host's memcpy (np.copyto), CuPy's pageable and pinned copies",
            ("direction", "strategy"), baseline=True),
]

# Where a strategy is the backend's host-memory strategy of the same meaning, the device's own
# reason for lacking it (DeviceInfo.host_memory) is the skip's reason.
HOST_MEMORY_NAME = {"pinned": "pinned", "mapped": "mapped", "zero-copy": "zero-copy", "svm-coarse": "svm"}


def words_of(cell: Cell) -> int:
    return cell.p["bytes"] // 4


def pattern_words(count: int, seed: int, first: int = 0) -> np.ndarray:
    """w(i) = (i * 2654435761) ^ seed for i in [first, first + count), in an aligned array."""
    out = aligned_empty(count, np.uint32)
    seed32 = np.uint32(seed)
    for start in range(0, count, PATTERN_CHUNK):
        stop = min(count, start + PATTERN_CHUNK)
        index = np.arange(first + start, first + stop, dtype=np.uint32)
        np.bitwise_xor(index * PATTERN_MULTIPLIER, seed32, out=out[start:stop])
    return out


def mixed(words: np.ndarray) -> np.ndarray:
    """What the overlap pipeline's kernel makes of the words (uint32 wraps, as on every device)."""
    return words * MIX_MULTIPLIER + MIX_INCREMENT


def first_difference(got: np.ndarray, want: np.ndarray) -> str:
    bad = np.flatnonzero(got != want)
    return (f"{bad.size} of {want.size} words differ, first at byte {4 * int(bad[0])}: "
            f"got {int(got[bad[0]]):#010x}, want {int(want[bad[0]]):#010x}")


class Transfer(Workload):
    def make_inputs(self, params: dict, rng: np.random.Generator) -> dict[str, np.ndarray]:
        seed = int(rng.integers(0, 2**32, dtype=np.uint64))
        return {"x": pattern_words(params["bytes"] // 4, seed), "seed": np.array([seed], np.uint32)}

    def reference(self, params: dict, inputs: dict) -> dict:
        return {}  # the words themselves: a transfer must deliver them unchanged

    def check(self, cell: Cell, inputs: dict, reference: dict, outputs: dict,
              context: dict | None = None) -> Check:
        got = np.asarray(outputs["data"]).reshape(-1)
        want = mixed(inputs["x"]) if self.trait(cell, "overlap") else inputs["x"]
        if got.dtype != np.uint32 or got.size != want.size:
            return Check(False, math.inf, math.inf, 0.0, f"got {got.size} {got.dtype} words, want {want.size} uint32")
        if np.array_equal(got, want):
            return Check(True, 0.0, 0.0, 0.0, "bit-exact")
        return Check(False, math.inf, math.inf, 0.0, first_difference(got, want))

    def traffic(self, cell: Cell) -> Traffic:
        """A transfer reads `bytes` and writes `bytes` (a memcpy's two streams: the copy roof's
        count); the overlap pipeline moves them twice (up and down) and reads + writes once more
        in its kernel."""
        nbytes = cell.p["bytes"]
        if self.trait(cell, "overlap"):
            return Traffic(3 * nbytes, 3 * nbytes, kind="copy")
        return Traffic(nbytes, nbytes, kind="copy")

    def work(self, cell: Cell) -> Work:
        return Work(cell.p["bytes"], "bytes")

    def curve_plots(self, run: dict) -> list:
        from gpgpu.workloads.transfer.curves import curve_plots

        return curve_plots(run)

    def invalid(self, cell: Cell) -> str | None:
        if cell.p["bytes"] % 4:
            return f"bytes={cell.p['bytes']} is not a whole number of 4-byte words"
        if self.trait(cell, "overlap") and words_of(cell) < cell.p["chunks"]:
            return f"{words_of(cell)} words cannot be cut into {cell.p['chunks']} chunks"
        return None


WORKLOAD = Transfer(
    "transfer",
    "host <-> device transfers: the strategy x direction x size matrix, unified memory, overlap",
    AXES,
    problem_axes=("bytes",),
    variants=VARIANTS,
    input_axes=("bytes",),
    readout=Readout(pivots=("strategy", "direction", "blocking"), table_pivot="strategy"),
    order=5,
)
