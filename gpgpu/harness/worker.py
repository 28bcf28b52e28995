"""The process that measures the cells of one device. Started with `spawn` (never fork after a
GL/CUDA context exists); the parent owns the results database, timeouts and restarts."""

from __future__ import annotations

import signal
import traceback
import zlib
from typing import Any

import numpy as np

from gpgpu import backends, plugins, workloads
from gpgpu.backends import kernelsrc
from gpgpu.harness import telemetry
from gpgpu.harness.measure import MeasureConfig, measure
from gpgpu.harness.shared_references import SharedReferences
from gpgpu.workloads.spec import Cell


def discover_main(conn) -> None:
    """Child process: every backend's availability and device descriptions, then exit."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    plugins.load()
    found: dict[str, Any] = {}
    for name in backends.BACKENDS:
        reason = backends.availability(name)
        entry: dict[str, Any] = {"reason": reason, "devices": []}
        if reason is None:
            try:
                for device in backends.module(name).open_devices():
                    entry["devices"].append(device.info.as_dict())
                    device.close()
            except Exception as exc:  # a driver that lists but cannot open is "unavailable"
                entry["reason"] = f"devices could not be opened: {type(exc).__name__}: {exc}"
        found[name] = entry
    conn.send(found)
    conn.close()


def open_device(slug: str):
    backend = slug.split(":", 1)[0]
    for device in backends.module(backend).open_devices():
        if device.info.slug == slug:
            return device
        device.close()
    raise RuntimeError(f"device {slug} is not present in this process")


def worker_main(slug: str, options: dict[str, Any], conn) -> None:
    """Child process: open one device, then measure each cell the parent sends until None."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's to handle
    plugins.load()
    kernelsrc.set_root(options.get("kernel_dir"))
    try:
        device = open_device(slug)
    except Exception as exc:
        conn.send(("error", f"{type(exc).__name__}: {exc}", traceback.format_exc()))
        return
    sampler, why_not = telemetry.sampler_for(device.info)
    device.info.features["telemetry"] = "nvml" if sampler is not None else why_not
    conn.send(("ready", device.info.as_dict()))
    measure = options.get("measure", {})
    cache = InputCache(options["seed"], SharedReferences(options.get("references")))
    last_workload = None
    while True:
        message = conn.recv()
        if message is None:
            break
        cell = Cell(message["workload"], message["variant"], message["device"],
                    tuple(tuple(kv) for kv in message["params"]))
        if cell.workload != last_workload:
            device.release_reused()  # the ceilings' gigabytes are not needed by the workloads
            last_workload = cell.workload
        # a workload may impose its own stopping rule (the ceilings: every fraction rests on them)
        config = MeasureConfig.from_dict({**measure, **workloads.get(cell.workload).measure})
        conn.send(("result", measure_one(cell, device, cache, config, sampler)))
    device.close()


def measure_one(cell: Cell, device, cache: "InputCache", config: MeasureConfig, sampler=None) -> dict[str, Any]:
    from gpgpu.errors import Skip

    workload = workloads.get(cell.workload)
    try:
        inputs, reference, seed = cache.get(workload, cell)
    except Skip as skip:
        return {"status": "skipped", "reason": skip.reason, "timer": device.info.timer}
    except Exception as exc:  # a bad input file or an allocation failure fails this cell only
        return {"status": "failed", "reason": f"inputs could not be made: {type(exc).__name__}: {exc}"[:400],
                "timer": device.info.timer, "error": {"trace": traceback.format_exc()}}
    record = measure(cell, workload, device, inputs, reference, config, sampler)
    record["seed"] = seed
    return record


class InputCache:
    """Inputs depend only on the input axes, and their float64 reference on the reference axes
    (the input axes and any the reference reads besides, e.g. cloth's substeps), so consecutive
    cells of one device (other variants, launch shapes) reuse them. Seeded per input state, so
    every backend's worker draws the same inputs, and their references can be shared (`shared`)."""

    def __init__(self, seed: int, shared: SharedReferences | None = None):
        self.seed = seed
        self.shared = shared or SharedReferences(None)
        self._key: tuple | None = None
        self._inputs: tuple | None = None  # (inputs, seed)
        self._reference_key: tuple | None = None
        self._reference: dict | None = None

    def get(self, workload, cell: Cell) -> tuple[dict, dict, list[int]]:
        key = (workload.name, tuple((k, cell.p[k]) for k in workload.input_axes))
        if key != self._key:
            seed = [self.seed, zlib.crc32(repr(key).encode())]
            self._key = self._inputs = self._reference_key = self._reference = None  # free the old first
            self._inputs = (workload.make_inputs(cell.p, np.random.default_rng(seed)), seed)
            self._key = key
        inputs, seed = self._inputs
        reference_key = (workload.name, tuple((k, cell.p.get(k)) for k in workload.reference_axes))
        if reference_key != self._reference_key:
            self._reference_key, self._reference = None, None
            self._reference = self.shared.get(seed, reference_key, lambda: workload.reference(cell.p, inputs))
            self._reference_key = reference_key
        return inputs, self._reference, seed
