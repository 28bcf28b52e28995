"""transfer in NVIDIA Warp: wp.copy from pageable and pinned host arrays, the CPU device's
zero-copy alias of a NumPy array, CUDA managed memory's first touch (wp.CudaManagedAllocator),
and the overlap pipeline on three wp.Streams (kernels/transfer/transfer_warp.py).

On CUDA the timer is a pair of events on the device's stream: host work between them (a memcpy
into managed memory) is inside the figure, since the idle stream stamps each event as it comes;
the overlap's streams wait on the start and the device's stream waits on them before the end.
Warp and its kernels are imported inside setup.
"""

from __future__ import annotations

import ctypes

import numpy as np

from gpgpu.backends import kernelsrc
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

KERNELS = "transfer/transfer_warp.py"
NO_MANAGED_ON_CPU = ("CUDA managed memory needs a CUDA device (wp.CudaManagedAllocator); a warp:cpu array is host "
                     "memory already")
OFFERED = {"pageable": None, "pinned": None, "zero-copy": None, "svm-fine": "Warp has no shared virtual memory",
           "persistent": "Warp has no persistent mapping (a GL buffer-storage strategy)"}


class Side:
    def __init__(self, device, cell: Cell, inputs: dict):
        self.device, self.wp, self.dev = device, device.wp, device.dev
        self.kernels = kernelsrc.warp_module(KERNELS)
        self.x, self.seed = inputs["x"], int(inputs["seed"][0])
        self.count = self.x.size
        self.blocking = cell.p.get("blocking", "yes") == "yes"

    def host_array(self, words: np.ndarray):
        """A non-owning wp.array over host words (the copy's host end)."""
        return self.wp.array(words, dtype=self.wp.uint32, device="cpu", copy=False)

    def empty(self):
        return self.wp.empty(self.count, dtype=self.wp.uint32, device=self.dev)

    def fill(self, array) -> None:
        wp = self.wp
        wp.launch(self.kernels.fill_pattern, dim=self.count, inputs=[array, wp.uint32(0), wp.uint32(self.seed)],
                  device=self.dev)
        self.device.synchronize()

    def read(self, array) -> np.ndarray:
        return self.device.download(array, (self.count,), np.uint32)

    def copied(self, dest, src):
        """The timed wp.copy: then a synchronize where blocking (on CUDA a pinned copy is async)."""
        wp, device, blocking = self.wp, self.device, self.blocking

        def run():
            wp.copy(dest, src)
            if blocking:
                device.synchronize()
        return run


# ---- bandwidth ------------------------------------------------------------------------------
def bandwidth(cell: Cell, device, inputs: dict) -> Launch:
    require_strategy(cell, device.info, OFFERED)
    if not device.is_cuda:
        require_blocking_form(cell, "warp:cpu copies synchronously inside wp.copy: there is no non-blocking form")
    side = Side(device, cell, inputs)
    strategy, direction = cell.p["strategy"], cell.p["direction"]
    move = {"pageable": pageable, "pinned": pinned, "zero-copy": zero_copy}[strategy](side, direction)
    move.keep = side
    return transfer_launch(cell, device, move, api="warp", strategy=strategy, direction=direction,
                           blocking=cell.p["blocking"])


def pageable(side: Side, direction: str) -> Move:
    target = side.empty()
    sync = " + wp.synchronize_device" if side.blocking else ""
    if direction == "upload":
        target.fill_(0xFFFFFFFF)
        return Move(side.copied(target, side.host_array(side.x)), lambda: side.read(target),
                    "wp.copy from pageable memory" + sync)
    host = poisoned(side.count)
    side.fill(target)
    return Move(side.copied(side.host_array(host), target), lambda: host.copy(), "wp.copy into pageable memory" + sync)


def pinned(side: Side, direction: str) -> Move:
    """The host words live in page-locked memory (wp.empty(pinned=True)): the DMA engine reads
    or writes them directly."""
    wp = side.wp
    staging = wp.empty(side.count, dtype=wp.uint32, device="cpu", pinned=True)
    view = staging.numpy()
    target = side.empty()
    sync = " + wp.synchronize_device" if side.blocking else ""
    if direction == "upload":
        np.copyto(view, side.x)
        target.fill_(0xFFFFFFFF)
        return Move(side.copied(target, staging), lambda: side.read(target), "wp.copy from a pinned array" + sync,
                    keep=staging)
    view.fill(0xFFFFFFFF)
    side.fill(target)
    return Move(side.copied(staging, target), lambda: view.copy(), "wp.copy into a pinned array" + sync, keep=staging)


def zero_copy(side: Side, direction: str) -> Move:
    """warp:cpu reads NumPy memory in place: the "upload" is making the alias (wp.array with
    copy=False), the "download" is viewing the array's memory as NumPy (.numpy())."""
    wp = side.wp
    if direction == "upload":
        box = {}

        def upload():
            box["array"] = wp.array(side.x, dtype=wp.uint32, device="cpu", copy=False)
        upload()
        return Move(upload, lambda: side.read(box["array"]), "wp.array(host, copy=False): an alias",
                    moves_data=False)
    host = poisoned(side.count)
    alias = side.host_array(host)
    side.fill(alias)
    box = {}

    def download():
        box["view"] = alias.numpy()
    download()
    return Move(download, lambda: np.array(box["view"]), "wp.array.numpy(): a view", moves_data=False, keep=alias)


# ---- unified: CUDA managed memory -------------------------------------------------------------
def unified(cell: Cell, device, inputs: dict) -> Launch:
    if not device.is_cuda:
        raise Skip(NO_MANAGED_ON_CPU)
    wp = device.wp
    if not getattr(device.dev, "is_managed_memory_supported", False) or not hasattr(wp, "CudaManagedAllocator"):
        raise Skip(f"{device.info.name}: this Warp or device has no CUDA managed memory (wp.CudaManagedAllocator)")
    side = Side(device, cell, inputs)
    touch, state = cell.p["touch"], {}
    host = poisoned(side.count)

    def fresh():
        state.clear()  # the previous allocation is freed before the next is made
        with wp.ScopedAllocator(side.dev, wp.CudaManagedAllocator()):
            state["array"] = side.empty()
        # the host's view of the same pages: a host access migrates them (or maps them) on demand
        state["view"] = np.ctypeslib.as_array((ctypes.c_uint32 * side.count).from_address(state["array"].ptr))
        if touch == "migrate-back":
            side.fill(state["array"])

    def fill():
        wp.launch(side.kernels.fill_pattern, dim=side.count, inputs=[state["array"], wp.uint32(0),
                                                                   wp.uint32(side.seed)], device=side.dev)

    steps = {"first-touch-host": (lambda: np.copyto(state["view"], side.x), "memcpy into fresh managed memory"),
             "first-touch-device": (fill, "fill kernel into fresh managed memory"),
             "migrate-back": (lambda: np.copyto(host, state["view"]), "memcpy out of managed memory a kernel wrote")}
    step, calls = steps[touch]
    arrived = (lambda: host.copy()) if touch == "migrate-back" else (lambda: side.read(state["array"]))
    fresh()
    move = Move(step, arrived, calls, reset=fresh, keep=side)
    return transfer_launch(cell, device, move, api="warp", memory="CUDA managed (cudaMallocManaged)", touch=touch)


# ---- overlap ---------------------------------------------------------------------------------
def overlap(cell: Cell, device, inputs: dict) -> Launch:
    schedule = cell.p["schedule"]
    if schedule == "out-of-order":
        raise Skip("Warp has streams, not out-of-order queues (schedule=overlapped runs one stream a stage)")
    if schedule == "overlapped" and not device.is_cuda:
        raise Skip("wp.Stream needs a CUDA device: warp:cpu runs every copy and kernel in order on the calling thread")
    side = Side(device, cell, inputs)
    wp = side.wp
    if device.is_cuda:  # only DMA from page-locked memory runs beside a kernel
        hosts = [wp.empty(side.count, dtype=wp.uint32, device="cpu", pinned=True) for _ in range(2)]
    else:
        hosts = [side.host_array(poisoned(side.count)) for _ in range(2)]
    h_in, h_out = hosts
    np.copyto(h_in.numpy(), side.x)
    d_in, d_out = side.empty(), side.empty()
    bounds = chunk_bounds(side.count, cell.p["chunks"])

    def stages(up, kernel, down):
        for start, stop in bounds:
            count = stop - start
            wp.copy(d_in, h_in, dest_offset=start, src_offset=start, count=count, stream=up)
            if kernel is not up:
                kernel.wait_event(up.record_event())
            wp.launch(side.kernels.mix_words, dim=count, inputs=[d_in, d_out, start], device=side.dev, stream=kernel)
            if down is not kernel:
                down.wait_event(kernel.record_event())
            wp.copy(h_out, d_out, dest_offset=start, src_offset=start, count=count, stream=down)

    def serial():
        stream = side.dev.stream if device.is_cuda else None
        stages(stream, stream, stream)

    schedules = {"serial": Move(serial, lambda: read_out(device, h_out), "one stream: copy, launch, copy per chunk",
                                keep=hosts)}
    if schedule == "overlapped":
        streams = [wp.Stream(side.dev) for _ in range(3)]

        def overlapped():
            main = side.dev.stream
            for stream in streams:  # after the timer's start event
                stream.wait_stream(main)
            stages(*streams)
            main.wait_stream(streams[2])  # the timer's end event after the last download
        schedules["overlapped"] = Move(overlapped, lambda: read_out(device, h_out), "three wp.Streams (upload, "
                                       "kernel, download) ordered by events", keep=(hosts, streams))
    return overlap_launch(cell, device, schedules, api="warp", host="pinned" if device.is_cuda else "pageable")


def read_out(device, h_out) -> np.ndarray:
    device.synchronize()
    return np.array(h_out.numpy())


IMPLEMENTATIONS = {"bandwidth": bandwidth, "unified": unified, "overlap": overlap}
UNSUPPORTED: dict[str, str] = {}
