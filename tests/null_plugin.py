"""A backend and a workload that need no GPU API (loaded with GPGPU_PLUGINS=null_plugin and this
folder on PYTHONPATH), so the runner's fault handling (crash, hang, failed check, interrupt,
resume) is tested wherever Python runs.

Backend `null`: one device, `null:cpu`, whose "kernels" are Python callables timed by wall clock.
Workload `faults`: the sum of n float32 values, computed by variants that behave or misbehave:
  ok     the right sum            wrong  a sum that is off by one (fails its check)
  raise  setup raises             crash  the worker process dies (os._exit in the launch)
  hang   the launch never returns slow   a right sum that takes `delay_ms` per launch
  poison the launch raises an error the device calls context-losing (CUDA's sticky error 700);
         every later setup in that process then fails, as a CUDA context's allocations do
"""

from __future__ import annotations

import os
import sys
import time
import types

import numpy as np

from gpgpu import backends, workloads
from gpgpu.backends.base import Device, DeviceInfo, wall_time
from gpgpu.errors import Skip
from gpgpu.workloads.axes import Axis
from gpgpu.workloads.common import host_memory_axis
from gpgpu.workloads.spec import Cell, Check, Launch, Traffic, Variant, Workload

# ---- the backend ----------------------------------------------------------------------------
NO_HOST_STRATEGY = "the null backend only copies"


class NullDevice(Device):
    def __init__(self) -> None:
        self.info = DeviceInfo(
            slug="null:cpu", backend="null", name="null device", vendor="none", kind="cpu",
            api_version="null 1", driver_version="1", compute_units=1, max_work_group_size=1024,
            max_work_item_sizes=[1024, 1, 1], local_mem_bytes=0, global_mem_bytes=2**30,
            host_memory={"copy": None, **{s: NO_HOST_STRATEGY for s in ("pinned", "mapped", "zero-copy", "svm")}},
            timer="wall+sync")

    def build(self, kernel, defines, **hints):
        return kernel

    def kernel_report(self, built, name=None) -> dict:
        return {"kernel": name or getattr(built, "__name__", "kernel")}

    def input_buffer(self, host: np.ndarray, strategy: str):
        if self.info.host_memory.get(strategy):
            raise Skip(f"host_memory={strategy}: {NO_HOST_STRATEGY}")
        return types.SimpleNamespace(arg=np.array(host), upload=lambda: None)

    def empty(self, shape, dtype):
        return np.empty(shape, dtype)

    def fill(self, buffer, value: float, count: int) -> None:
        buffer.reshape(-1)[:count] = value

    def download(self, buffer, shape, dtype) -> np.ndarray:
        return np.array(buffer, dtype=dtype).reshape(shape)

    def time(self, run) -> float:
        return wall_time(run, self.synchronize)

    def synchronize(self) -> None:
        """Python calls return when done."""

    def context_lost(self, error: BaseException) -> str | None:
        return "the null context is poisoned" if POISON_MESSAGE in str(error) else None


POISON_MESSAGE = "illegal address on purpose"
_poisoned = False  # per worker process, as a CUDA context is


backend = types.ModuleType("null_backend")
backend.availability = lambda: None
backend.open_devices = lambda: [NullDevice()]


# ---- the workload ---------------------------------------------------------------------------
class Faults(Workload):
    def make_inputs(self, params: dict, rng: np.random.Generator) -> dict:
        return {"x": rng.integers(0, 8, params["n"]).astype(np.float32)}

    def reference(self, params: dict, inputs: dict) -> dict:
        return {"result": float(inputs["x"].sum(dtype=np.float64))}

    def check(self, cell: Cell, inputs: dict, reference: dict, outputs: dict, context: dict | None = None) -> Check:
        got = float(np.asarray(outputs["result"]).reshape(-1)[0])
        err = abs(got - reference["result"])
        return Check(err == 0, err, err / max(abs(reference["result"]), 1.0), 0.0, "exact integer sum")

    def traffic(self, cell: Cell) -> Traffic:
        return Traffic(4 * cell.p["n"], 4, cell.p["n"], kind="read")


def _setup(cell: Cell, device, inputs: dict) -> Launch:
    if _poisoned:
        raise RuntimeError("failed to allocate: the context was poisoned by an earlier cell")
    if cell.variant == "raise":
        raise RuntimeError("setup failed on purpose")
    x = device.input_buffer(inputs["x"], cell.p["host_memory"]).arg
    out = device.empty(1, np.float32)
    device.fill(out, np.nan, 1)

    def run() -> None:
        if cell.variant == "crash":
            sys.stdout.flush()
            os._exit(77)
        if cell.variant == "hang":
            time.sleep(3600)
        if cell.variant == "slow":
            time.sleep(cell.p["delay_ms"] / 1000)
        if cell.variant == "poison":
            global _poisoned
            _poisoned = True
            raise RuntimeError(POISON_MESSAGE)
        out[0] = x.sum(dtype=np.float64) + (1.0 if cell.variant == "wrong" else 0.0)

    return Launch(run=run, outputs=lambda: {"result": out.copy()})


VARIANTS = ("ok", "wrong", "raise", "crash", "hang", "slow", "poison")
implementations = types.ModuleType("null_plugin.faults_null")
implementations.IMPLEMENTATIONS = {v: _setup for v in VARIANTS}

FAULTS = Faults(
    "faults", "sums that behave or misbehave (a test fixture)",
    [Axis("n", "int", (1000,), minimum=1, maximum=2**24), host_memory_axis(),
     Axis("delay_ms", "int", (0,), minimum=0, maximum=10_000, role="launch")],
    problem_axes=("n", "host_memory"),
    variants=[Variant(v, f"{v} (fixture)", ("delay_ms",) if v == "slow" else ()) for v in VARIANTS],
    input_axes=("n",), order=999)
FAULTS.implementations = lambda name: implementations if name == "null" else None  # type: ignore[method-assign]

backends.register("null", backend, kernel=False)
workloads.register(FAULTS)
