"""The physical cap over a transfer, and the judgment of a figure against it.

A discrete GPU's transfers cross its PCIe link: the cap is the link's payload rate per direction,
from the generation and width NVML (or nvidia-smi) reports as the most this GPU and this system
can train to, else a stated PCIe 5.0 x16. A CPU device's "transfers" are copies in host memory:
the cap is the host's own memcpy (np.copyto between aligned arrays) of the same size, measured in
this process, the fastest of a few (interference only slows a copy). A payload rate above its cap
by more than ABOVE_CAP_SLACK cannot be a transfer: the data did not move (the memory is shared, or
the API deferred the copy), and the cell is flagged `zero_copy` instead of read as a bandwidth.
"""

from __future__ import annotations

import functools
import shutil
import subprocess
import time
from dataclasses import asdict, dataclass

import numpy as np

from gpgpu.workloads.common import aligned_empty

# GB/s of payload per lane and direction after line encoding (8b/10b up to gen 2, 128b/130b
# from gen 3; gen 6 is FLIT-coded PAM4: 64 GT/s at 242/256).
PCIE_LANE_GBPS = {1: 0.25, 2: 0.5, 3: 8 * 128 / 130 / 8, 4: 16 * 128 / 130 / 8, 5: 32 * 128 / 130 / 8,
                  6: 64 * 242 / 256 / 8}
STATED_GEN, STATED_WIDTH = 5, 16
ABOVE_CAP_SLACK = 0.25  # a cap measured on a shared VM is noisy; a real no-copy is orders above it
HOST_COPY_REPEATS = 3
HOST_COPY_MIN_BYTES = 64 * 2**10  # below this a memcpy's time is its call: judge at this size
DRAM_COPY_BYTES, DRAM_COPY_REPEATS = 256 * 2**20, 5  # the floor under the CPU caps of DRAM-sized copies
DRAM_FLOOR_FROM = 8 * 2**20


@dataclass(frozen=True)
class Cap:
    """The most payload (GB/s, one direction) a real transfer of this cell could move."""

    gbps: float
    source: str

    def as_dict(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class Verdict:
    payload_gbps: float
    cap_gbps: float
    zero_copy: bool  # above the cap: no data can have crossed; not a bandwidth
    ratio: float  # payload over cap

    def as_dict(self) -> dict:
        return asdict(self)


def judge(nbytes: int, seconds: float, cap: Cap | float) -> Verdict:
    """A transfer of `nbytes` that took `seconds` against its cap."""
    cap_gbps = cap.gbps if isinstance(cap, Cap) else float(cap)
    payload = nbytes / seconds / 1e9 if seconds > 0 else float("inf")
    ratio = payload / cap_gbps if cap_gbps else float("inf")
    return Verdict(payload, cap_gbps, ratio > 1 + ABOVE_CAP_SLACK, ratio)


def pcie_cap(generation: int, width: int, how: str) -> Cap:
    lane = PCIE_LANE_GBPS.get(generation)
    if lane is None or width <= 0:
        return stated_pcie_cap(f"{how} reported gen {generation} x{width}, which is not a PCIe link this knows")
    return Cap(lane * width, f"PCIe {generation}.0 x{width} ({how})")


def stated_pcie_cap(why: str) -> Cap:
    return Cap(PCIE_LANE_GBPS[STATED_GEN] * STATED_WIDTH,
               f"stated PCIe {STATED_GEN}.0 x{STATED_WIDTH}: {why}")


@functools.cache
def gpu_link_cap(pci_bus_id: str | None = None) -> Cap:
    """The GPU's PCIe link, from NVML, else nvidia-smi, else the stated cap (the reason kept)."""
    why = []
    for probe in (_nvml_link, _smi_link):
        try:
            found = probe(pci_bus_id)
        except Exception as exc:  # noqa: BLE001 - every failure is a reason to try the next source
            why.append(f"{probe.__name__[1:]}: {type(exc).__name__}: {exc}"[:160])
            continue
        if found is not None:
            return found
    return stated_pcie_cap("the link was not readable (" + "; ".join(why) + ")")


def _nvml_link(pci_bus_id: str | None) -> Cap:
    import pynvml

    pynvml.nvmlInit()
    try:
        handle = (pynvml.nvmlDeviceGetHandleByPciBusId(pci_bus_id) if pci_bus_id
                  else pynvml.nvmlDeviceGetHandleByIndex(0))
        generation = pynvml.nvmlDeviceGetMaxPcieLinkGeneration(handle)
        width = pynvml.nvmlDeviceGetMaxPcieLinkWidth(handle)
    finally:
        pynvml.nvmlShutdown()
    # the most this GPU *and this system* train to: the current link idles at a lower generation
    return pcie_cap(int(generation), int(width), "NVML max link")


def _smi_link(pci_bus_id: str | None) -> Cap:
    smi = shutil.which("nvidia-smi")
    if smi is None:
        raise FileNotFoundError("nvidia-smi is not on PATH")
    query = [smi, "--query-gpu=pcie.link.gen.max,pcie.link.width.max", "--format=csv,noheader,nounits"]
    query += [f"--id={pci_bus_id}"] if pci_bus_id else ["--id=0"]
    line = subprocess.run(query, capture_output=True, text=True, timeout=20, check=True).stdout.strip()
    generation, width = (int(v) for v in line.splitlines()[0].split(","))
    return pcie_cap(generation, width, "nvidia-smi max link")


@functools.cache
def fastest_memcpy(nbytes: int, repeats: int) -> float:
    """GB/s of the fastest of `repeats` np.copyto of `nbytes` between two aligned arrays, both
    touched first (page faults are not the copy)."""
    words = nbytes // 4
    source, target = aligned_empty(words, np.uint32), aligned_empty(words, np.uint32)
    source.fill(1)
    target.fill(0)
    best = float("inf")
    for _ in range(repeats):
        start = time.perf_counter()
        np.copyto(target, source)
        best = min(best, time.perf_counter() - start)
    return 4 * words / best / 1e9


def host_copy_cap(nbytes: int) -> Cap:
    """The host's memcpy at this size, from 8 MiB up never below its memcpy from DRAM (a 256 MiB copy): a copy
    of a cache-resident size may run at the cache's rate, but no copy is slower than DRAM's,
    and on a shared machine one short measurement of a mid size can read well below it."""
    size = max(nbytes, HOST_COPY_MIN_BYTES)
    repeats = HOST_COPY_REPEATS * (1 if size >= 2**24 else 10)  # small copies are cheap: take more
    here = fastest_memcpy(size, repeats)
    # below a few MiB the copy stays in cache, far above DRAM's rate: the floor (512 MiB of
    # arrays, ~0.5 s once a process) is only needed where a size's own copy reaches DRAM
    dram = fastest_memcpy(DRAM_COPY_BYTES, DRAM_COPY_REPEATS) if size >= DRAM_FLOOR_FROM else 0.0
    if here >= dram:
        return Cap(here, f"host memcpy of {_size_text(size)} (np.copyto, fastest of {repeats})")
    return Cap(dram, f"host memcpy from DRAM ({_size_text(DRAM_COPY_BYTES)}, np.copyto, fastest of "
                     f"{DRAM_COPY_REPEATS}): above this size's {here:.3g} GB/s")


def cap_for(info, nbytes: int, pci_bus_id: str | None = None) -> Cap:
    """The cap over a transfer of `nbytes` on this device: host memcpy for a CPU device (its
    memory is the host's), the PCIe link for a GPU."""
    if info.kind == "cpu":
        return host_copy_cap(nbytes)
    return gpu_link_cap(pci_bus_id)


def _size_text(nbytes: int) -> str:
    for unit, scale in (("GiB", 2**30), ("MiB", 2**20), ("KiB", 2**10)):
        if nbytes >= scale:
            return f"{nbytes / scale:g} {unit}"
    return f"{nbytes} B"
