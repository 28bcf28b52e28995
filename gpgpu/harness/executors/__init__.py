"""Executors: who measures a run's cells, and where. The runner plans, stores and resumes; an
executor finds the devices (`discover`) and measures the cells of each (`measure`), handing every
record to the runner's sink as it arrives.

  local  (local.py)          this host's devices, device groups in parallel (groups.py)
  ray    (ray_executor.py)   a Ray cluster's nodes, each cell a task asking for its device's
                             resource (ray_resources.py names them); imported only when chosen,
                             so the package works without ray
"""

from __future__ import annotations

from gpgpu.errors import GpgpuError

NAMES = ("local", "ray")


def create(options):
    """The executor RunOptions ask for (`executor`, `parallel`, `address`)."""
    name = getattr(options, "executor", "local")
    parallel = getattr(options, "parallel", "auto")
    if name == "local":
        if getattr(options, "address", None):
            raise GpgpuError("--address names a Ray cluster: use it with --executor ray")
        from gpgpu.harness.executors.local import LocalExecutor

        return LocalExecutor(parallel)
    if name == "ray":
        from gpgpu.harness.executors.ray_executor import RayExecutor

        return RayExecutor(getattr(options, "address", None), parallel)
    raise GpgpuError(f"--executor must be one of {', '.join(NAMES)}; got {name!r}")
