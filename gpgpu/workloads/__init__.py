"""Workload registry. Every subpackage of gpgpu/workloads/ that exposes WORKLOAD is a workload:
adding one is adding its folder (no list to edit). Plugins (gpgpu.plugins) may register more.
Tables and runs take workloads in the order their specs declare (Workload.order, then name)."""

from __future__ import annotations

import importlib
import pkgutil

from gpgpu.errors import BadInput
from gpgpu.workloads.spec import Workload

CEILING = "ceiling"  # measured per device, not swept by users
_registry: dict[str, Workload] = {}
_discovered = False


def _discover() -> dict[str, Workload]:
    global _discovered
    if not _discovered:
        for info in pkgutil.iter_modules(__path__):
            if info.ispkg:
                spec = getattr(importlib.import_module(f"{__name__}.{info.name}"), "WORKLOAD", None)
                if isinstance(spec, Workload):
                    _registry.setdefault(spec.name, spec)
        _discovered = True
    return _registry


def register(spec: Workload) -> None:
    """Add a workload that lives outside this package (a plugin's)."""
    _discover()
    _registry[spec.name] = spec


def names() -> list[str]:
    """The user-facing workloads, in their declared order (the ceilings excluded)."""
    specs = [s for s in _discover().values() if s.name != CEILING]
    return [s.name for s in sorted(specs, key=lambda s: (s.order, s.name))]


def get(name: str) -> Workload:
    found = _discover()
    if name not in found:
        raise BadInput("workload", name, names())
    return found[name]
