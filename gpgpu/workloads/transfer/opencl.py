"""transfer in OpenCL (pyopencl): every host strategy, fine-grain SVM's first touch, and the overlap
pipeline across three in-order queues or one out-of-order queue (kernels/transfer/transfer.cl).

The timer reads the events `run` returns: a marker before the first call and one after the last,
so host-side work between them (a memcpy through a mapping) is inside the figure.
"""

from __future__ import annotations

import numpy as np

from gpgpu.errors import Skip
from gpgpu.workloads.spec import Cell, Launch
from gpgpu.workloads.transfer.launch import (
    Move,
    chunk_bounds,
    overlap_launch,
    poisoned,
    require_blocking_form,
    require_strategy,
    transfer_launch,
)

KERNEL_FILE = "transfer/transfer.cl"
GROUP = 256
SVM_ALIGNMENT = 128  # bytes: PoCL 3.0 refuses clSVMAlloc alignments above 128 (OUT_OF_RESOURCES)
OFFERED = {
    "pageable": None, "pinned": None, "mapped": None, "zero-copy": None, "svm-coarse": None, "svm-fine": None,
    "persistent": "OpenCL has no persistent mapping: a mapped buffer is unmapped before kernels use it "
                  "(fine-grain SVM, svm-fine, is its analogue)",
}
HOST_STORES = "the host's own stores move the data: there is no non-blocking form"


class Side:
    """The device, its queue and its kernels, for one cell."""

    def __init__(self, device, cell: Cell, inputs: dict):
        self.device, self.cl, self.q = device, device.cl, device.queue
        self.x, self.seed = inputs["x"], np.uint32(inputs["seed"][0])
        self.count = self.x.size
        self.blocking = cell.p.get("blocking", "yes") == "yes"
        self.program = device.build(KERNEL_FILE, {})
        self.keep: list = []  # buffers behind mapped views and SVM arrays, held by the Move

    def buffer(self, flags=0, hostbuf=None):
        mf = self.cl.mem_flags
        return self.cl.Buffer(self.device.ctx, mf.READ_WRITE | flags, self.x.nbytes, hostbuf=hostbuf)

    def fill(self, arg, count: int | None = None, first: int = 0, queue=None, wait_for=None):
        """The pattern written by the device (what a download must bring back)."""
        count = self.count if count is None else count
        size = -(-count // GROUP) * GROUP
        return self.program.kernel("fill_pattern")(queue or self.q, (size,), (GROUP,), arg, np.uint32(count),
                                     np.uint32(first), self.seed, wait_for=wait_for)

    def read(self, buffer) -> np.ndarray:
        """A plain blocking read of a device buffer: how an upload's arrival is checked."""
        out = np.empty(self.count, np.uint32)
        self.cl.enqueue_copy(self.q, out, buffer, is_blocking=True)
        return out

    def bracketed(self, step, host_only: bool = False):
        """`step` between two markers: the timer spans it, host work included (see `bracket`)."""
        return bracket(self.cl, self.q, step, host_only=host_only)

    def mapped_view(self, buffer, flags):
        view, event = self.cl.enqueue_map_buffer(self.q, buffer, flags, 0, (self.count,), np.uint32,
                                                 is_blocking=self.blocking)
        if not self.blocking:
            event.wait()
        return view


def bracket(cl, queue, step, first_queue=None, host_only: bool = False):
    """The timed callable: a marker, `step`, a marker after it (or, where `step` returns its own
    last event, that event: it may be on another queue). Where the step is host work alone (a
    memcpy into fine-grain SVM), the host waits for the first marker first: a PoCL worker thread
    may pick a marker up late, and a start stamped after the memcpy would leave it out. Enqueued
    work needs no wait: the in-order queue runs it after the marker."""
    def run():
        start = cl.enqueue_marker(first_queue or queue)
        if host_only:
            start.wait()
        last = step()
        return [start, last if isinstance(last, cl.Event) and first_queue else cl.enqueue_marker(queue)]
    return run


# ---- bandwidth: one strategy, one direction ----------------------------------------------------
def bandwidth(cell: Cell, device, inputs: dict) -> Launch:
    require_strategy(cell, device.info, {**OFFERED, "svm-fine": None if device.info.features.get("svm_fine")
                                         else "device has no fine-grain buffer SVM",
                                         "svm-coarse": None if device.info.features.get("svm_coarse")
                                         else "device has no coarse-grain buffer SVM"})
    strategy = cell.p["strategy"]
    if strategy == "svm-fine":
        require_blocking_form(cell, HOST_STORES)
    side = Side(device, cell, inputs)
    make = {"pageable": pageable, "pinned": pinned, "mapped": mapped, "zero-copy": zero_copy,
            "svm-coarse": svm_coarse, "svm-fine": svm_fine}[strategy]
    move = make(side, cell.p["direction"])
    move.keep = side
    device.synchronize()
    return transfer_launch(cell, device, move, api="opencl", strategy=strategy, direction=cell.p["direction"],
                           blocking=cell.p["blocking"])


def pageable(side: Side, direction: str) -> Move:
    cl, q, blocking = side.cl, side.q, side.blocking
    dbuf = side.buffer()
    if direction == "upload":
        cl.enqueue_fill_buffer(q, dbuf, np.uint32(0xFFFFFFFF), 0, side.x.nbytes)
        step = lambda: cl.enqueue_copy(q, dbuf, side.x, is_blocking=blocking)  # noqa: E731
        return Move(side.bracketed(step), lambda: side.read(dbuf), "clEnqueueWriteBuffer from pageable memory")
    host = poisoned(side.count)
    side.fill(dbuf)
    step = lambda: cl.enqueue_copy(q, host, dbuf, is_blocking=blocking)  # noqa: E731
    return Move(side.bracketed(step), lambda: host.copy(), "clEnqueueReadBuffer into pageable memory")


def pinned(side: Side, direction: str) -> Move:
    """The host data lives in page-locked memory (an ALLOC_HOST_PTR buffer, mapped once): the
    DMA engine reads or writes it directly (bandwidthTest's --memory=pinned)."""
    cl, q, blocking = side.cl, side.q, side.blocking
    staging = side.buffer(cl.mem_flags.ALLOC_HOST_PTR)
    host, _ = cl.enqueue_map_buffer(q, staging, cl.map_flags.READ | cl.map_flags.WRITE, 0, (side.count,),
                                    np.uint32, is_blocking=True)
    side.keep.append(staging)  # the mapping lives as long as the cell
    dbuf = side.buffer()
    if direction == "upload":
        np.copyto(host, side.x)
        cl.enqueue_fill_buffer(q, dbuf, np.uint32(0xFFFFFFFF), 0, side.x.nbytes)
        step = lambda: cl.enqueue_copy(q, dbuf, host, is_blocking=blocking)  # noqa: E731
        return Move(side.bracketed(step), lambda: side.read(dbuf), "clEnqueueWriteBuffer from a mapped "
                                                                    "ALLOC_HOST_PTR buffer")
    host.fill(0xFFFFFFFF)
    side.fill(dbuf)
    step = lambda: cl.enqueue_copy(q, host, dbuf, is_blocking=blocking)  # noqa: E731
    return Move(side.bracketed(step), lambda: host.copy(), "clEnqueueReadBuffer into a mapped ALLOC_HOST_PTR buffer")


def mapped(side: Side, direction: str) -> Move:
    """The device buffer is host-allocatable (ALLOC_HOST_PTR): map it, memcpy, unmap, every time."""
    cl, q = side.cl, side.q
    dbuf = side.buffer(cl.mem_flags.ALLOC_HOST_PTR)
    if direction == "upload":
        def step():
            view = side.mapped_view(dbuf, cl.map_flags.WRITE_INVALIDATE_REGION)
            np.copyto(view, side.x)
            view.base.release(q)
        return Move(side.bracketed(step), lambda: side.read(dbuf), "clEnqueueMapBuffer(WRITE_INVALIDATE_REGION), "
                                                                    "memcpy, clEnqueueUnmapMemObject")
    host = poisoned(side.count)
    side.fill(dbuf)

    def step():
        view = side.mapped_view(dbuf, cl.map_flags.READ)
        np.copyto(host, view)
        view.base.release(q)
    return Move(side.bracketed(step), lambda: host.copy(), "clEnqueueMapBuffer(READ), memcpy, "
                                                            "clEnqueueUnmapMemObject")


def zero_copy(side: Side, direction: str) -> Move:
    """The device buffer wraps the aligned host array (USE_HOST_PTR): a map / unmap is the
    synchronization the spec asks for; a device sharing host memory copies nothing."""
    cl, q = side.cl, side.q
    host = side.x if direction == "upload" else poisoned(side.count)
    dbuf = side.buffer(cl.mem_flags.USE_HOST_PTR, hostbuf=host)
    flags = cl.map_flags.WRITE if direction == "upload" else cl.map_flags.READ
    if direction == "download":
        side.fill(dbuf)

    def step():
        side.mapped_view(dbuf, flags).base.release(q)

    def arrived():
        if direction == "upload":
            return side.read(dbuf)
        view = side.mapped_view(dbuf, cl.map_flags.READ)
        words = np.array(view)
        view.base.release(q)
        q.finish()
        return words
    return Move(side.bracketed(step), arrived, f"clEnqueueMapBuffer({'WRITE' if direction == 'upload' else 'READ'}) "
                                               "+ unmap of a USE_HOST_PTR buffer", moves_data=False)


def svm_coarse(side: Side, direction: str) -> Move:
    """Coarse-grain SVM: one pointer for host and device, made consistent by map / unmap."""
    cl, q = side.cl, side.q
    shared = cl.csvm_empty(side.device.ctx, (side.count,), np.uint32, alignment=SVM_ALIGNMENT)
    svm = cl.SVM(shared)
    side.keep.append(shared)
    flags = cl.map_flags.WRITE_INVALIDATE_REGION if direction == "upload" else cl.map_flags.READ

    def through_map(copy):
        mapping = svm.map(q, flags, is_blocking=side.blocking)
        if not side.blocking:
            mapping.event.wait()
        copy()
        mapping.release(q)

    if direction == "upload":
        with svm.map_rw(q) as view:
            view.fill(0xFFFFFFFF)
        step = lambda: through_map(lambda: np.copyto(shared, side.x))  # noqa: E731
        return Move(side.bracketed(step), lambda: svm_read(side, svm), "clEnqueueSVMMap(WRITE_INVALIDATE_REGION), "
                                                                        "memcpy, clEnqueueSVMUnmap")
    host = poisoned(side.count)
    side.fill(svm)
    step = lambda: through_map(lambda: np.copyto(host, shared))  # noqa: E731
    return Move(side.bracketed(step), lambda: host.copy(), "clEnqueueSVMMap(READ), memcpy, clEnqueueSVMUnmap")


def svm_read(side: Side, svm) -> np.ndarray:
    with svm.map_ro(side.q) as view:
        return np.array(view)


def svm_fine(side: Side, direction: str) -> Move:
    """Fine-grain buffer SVM: host and device see each other's writes at synchronization points,
    no map: the transfer is the host's memcpy into (or out of) the shared allocation."""
    cl = side.cl
    shared = cl.fsvm_empty(side.device.ctx, (side.count,), np.uint32, alignment=SVM_ALIGNMENT)
    side.keep.append(shared)
    if direction == "upload":
        shared.fill(0xFFFFFFFF)
        step = lambda: np.copyto(shared, side.x)  # noqa: E731
        return Move(side.bracketed(step, host_only=True), lambda: read_after_kernel(side, shared),
                    "memcpy into fine-grain SVM")
    host = poisoned(side.count)
    side.fill(cl.SVM(shared))
    side.q.finish()
    step = lambda: np.copyto(host, shared)  # noqa: E731
    return Move(side.bracketed(step, host_only=True), lambda: host.copy(), "memcpy out of fine-grain SVM")


def read_after_kernel(side: Side, shared: np.ndarray) -> np.ndarray:
    """What the device sees of fine-grain SVM the host wrote: a kernel copies it into a buffer,
    which is read back."""
    out = side.buffer()
    size = -(-side.count // GROUP) * GROUP
    side.program.kernel("copy_words")(side.q, (size,), (GROUP,), side.cl.SVM(shared), out, np.uint32(side.count))
    return side.read(out)


# ---- unified: fine-grain SVM's first touch and migration ----------------------------------------
def unified(cell: Cell, device, inputs: dict) -> Launch:
    if not device.info.features.get("svm_fine"):
        raise Skip("unified memory here is fine-grain buffer SVM, which this device does not offer")
    side = Side(device, cell, inputs)
    cl, touch = side.cl, cell.p["touch"]
    state: dict = {}
    host = poisoned(side.count)

    def fresh():
        state.pop("shared", None)  # the previous allocation is freed before the next is made
        state["shared"] = cl.fsvm_empty(device.ctx, (side.count,), np.uint32, alignment=SVM_ALIGNMENT)
        if touch == "migrate-back":
            side.fill(cl.SVM(state["shared"]))
            side.q.finish()

    steps = {
        "first-touch-host": (lambda: np.copyto(state["shared"], side.x), "memcpy into fresh fine-grain SVM"),
        "first-touch-device": (lambda: side.fill(cl.SVM(state["shared"])), "fill kernel into fresh fine-grain SVM"),
        "migrate-back": (lambda: np.copyto(host, state["shared"]), "memcpy out of fine-grain SVM a kernel wrote"),
    }
    step, calls = steps[touch]

    def arrived():
        if touch == "migrate-back":
            return host.copy()
        if touch == "first-touch-host":
            return read_after_kernel(side, state["shared"])
        return np.array(state["shared"])

    fresh()
    move = Move(side.bracketed(step, host_only=touch != "first-touch-device"), arrived, calls, reset=fresh,
                keep=side)
    return transfer_launch(cell, device, move, api="opencl", memory="fine-grain buffer SVM", touch=touch)


# ---- overlap: upload, kernel, download of chunks -----------------------------------------------
SCHEDULE_CALLS = {"serial": "one in-order queue",
                  "overlapped": "three in-order queues (upload, kernel, download) chained by events",
                  "out-of-order": "one out-of-order queue, stages chained by events"}


def overlap(cell: Cell, device, inputs: dict) -> Launch:
    side = Side(device, cell, inputs)
    props = side.cl.command_queue_properties
    host_in, host_out = host_memory(side), host_memory(side)
    np.copyto(host_in, side.x)
    host_out.fill(0xFFFFFFFF)
    buffers = (host_in, host_out, side.buffer(), side.buffer())

    def queue(extra=0):
        return side.cl.CommandQueue(device.ctx, device.dev, properties=props.PROFILING_ENABLE | extra)

    serial = queue()
    queues = {"serial": (serial, serial, serial)}
    if cell.p["schedule"] == "overlapped":
        queues["overlapped"] = (queue(), queue(), queue())
    elif cell.p["schedule"] == "out-of-order":
        if not device.dev.queue_properties & props.OUT_OF_ORDER_EXEC_MODE_ENABLE:
            raise Skip(f"{device.info.name} has no out-of-order command queues")
        unordered = queue(props.OUT_OF_ORDER_EXEC_MODE_ENABLE)
        queues["out-of-order"] = (unordered, unordered, unordered)
    schedules = {name: pipeline(side, buffers, qs, chunk_bounds(side.count, cell.p["chunks"]), SCHEDULE_CALLS[name])
                 for name, qs in queues.items()}
    return overlap_launch(cell, device, schedules, api="opencl",
                          host="pinned (ALLOC_HOST_PTR)" if device.info.kind == "gpu" else "pageable")


def pipeline(side: Side, buffers, stage_queues, bounds, calls: str) -> Move:
    """Per chunk: upload on the first queue, mix on the second once it is in, download on the
    third once mixed; every command waits on its own chunk's previous stage only."""
    cl = side.cl
    host_in, host_out, d_in, d_out = buffers
    up_q, k_q, down_q = stage_queues
    mix = side.program.kernel("mix_words")
    distinct = list(dict.fromkeys(stage_queues))

    def step():
        last = None
        for start, stop in bounds:
            count = stop - start
            up = cl.enqueue_copy(up_q, d_in, host_in[start:stop], dst_offset=4 * start, is_blocking=False)
            size = -(-count // GROUP) * GROUP
            k = mix(k_q, (size,), (GROUP,), d_in, d_out, np.uint32(count), np.uint32(start), wait_for=[up])
            last = cl.enqueue_copy(down_q, host_out[start:stop], d_out, src_offset=4 * start, is_blocking=False,
                                   wait_for=[k])
            for q in distinct:  # each chunk's stages may start while the next is enqueued
                q.flush()
        return last  # the last download waits on everything before it

    def run():
        for q in distinct:  # the previous run is over before this one starts
            q.finish()
        return timed()

    timed = bracket(cl, down_q, step, first_queue=up_q)

    def arrived():
        for q in distinct:
            q.finish()
        return host_out.copy()
    return Move(run, arrived, calls, keep=buffers)


def host_memory(side: Side) -> np.ndarray:
    """The overlap pipeline's host arrays: pinned on a GPU (only DMA from page-locked memory runs
    beside a kernel), aligned pageable memory on a CPU device (whose memory is the host's)."""
    if side.device.info.kind != "gpu":
        return poisoned(side.count)
    cl = side.cl
    staging = side.buffer(cl.mem_flags.ALLOC_HOST_PTR)
    view, _ = cl.enqueue_map_buffer(side.q, staging, cl.map_flags.READ | cl.map_flags.WRITE, 0, (side.count,),
                                    np.uint32, is_blocking=True)
    side.keep.append(staging)  # the mapping lives as long as the cell
    return view


IMPLEMENTATIONS = {"bandwidth": bandwidth, "unified": unified, "overlap": overlap}
UNSUPPORTED: dict[str, str] = {}
