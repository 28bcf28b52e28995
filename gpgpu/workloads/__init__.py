"""Workload registry: each subpackage exposes WORKLOAD; looked up by name, no dispatch chains."""

from __future__ import annotations

import importlib

from gpgpu.errors import BadInput
from gpgpu.workloads.spec import Workload

# Order is the order of tables and runs. `ceiling` is measured per device, not swept by users.
WORKLOADS = ("reduce", "blur", "conv2d")
CEILING = "ceiling"


def get(name: str) -> Workload:
    if name not in WORKLOADS and name != CEILING:
        raise BadInput("workload", name, list(WORKLOADS))
    return importlib.import_module(f"gpgpu.workloads.{name}").WORKLOAD
