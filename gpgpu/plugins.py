"""Plugins: the modules named in the GPGPU_PLUGINS environment variable (comma-separated import
names), imported once per process. A plugin registers backends (gpgpu.backends.register) or
workloads (gpgpu.workloads.register) that live outside this package. The CLI loads them first, and
every worker process loads them again (spawned children inherit the environment), so a plugin's
cells run like any other. The test suite's null backend is one (tests/null_plugin.py)."""

from __future__ import annotations

import importlib
import os

from gpgpu.errors import GpgpuError

ENV = "GPGPU_PLUGINS"
_loaded: set[str] = set()


def load() -> None:
    for name in filter(None, (n.strip() for n in os.environ.get(ENV, "").split(","))):
        if name in _loaded:
            continue
        try:
            importlib.import_module(name)
        except ImportError as exc:
            raise GpgpuError(f"{ENV} names {name!r}, which cannot be imported: {exc}") from None
        _loaded.add(name)
