"""The installed warp package's own examples and benchmarks, loaded from their files: the
side-by-side baselines (sph: example_sph; particles: example_dem; cloth: benchmark_cloth_*).

They are loaded by path, not imported: warp's examples are not an importable package in every
release, and the numpy/cupy/jax cloth scripts must load without importing warp itself. Nothing of
them is copied into this suite; a cell runs the file the installed warp ships."""

from __future__ import annotations

import importlib.util
import sys
import types
from pathlib import Path

from gpgpu.errors import Skip, missing_package


def warp_package_dir() -> Path:
    """The installed warp package's folder, found without importing it; Skip where it is missing."""
    spec = importlib.util.find_spec("warp")
    if spec is None or not spec.origin:
        raise Skip(missing_package("warp-lang", ": this cell runs a script its package ships"))
    return Path(spec.origin).resolve().parent


def load(relative: str) -> types.ModuleType:
    """warp/<relative> (say "examples/core/example_dem.py") as a module, once per process. It is
    registered in sys.modules before it runs: Warp resolves a kernel's module through it."""
    path = warp_package_dir() / relative
    if not path.is_file():
        raise Skip(f"the installed warp package has no {relative} ({path})")
    name = "gpgpu_warp_" + relative.replace("/", "_").removesuffix(".py")
    module = sys.modules.get(name)
    if module is None:
        loader = importlib.util.spec_from_file_location(name, path)
        module = importlib.util.module_from_spec(loader)
        sys.modules[name] = module
        try:
            loader.loader.exec_module(module)
        except ImportError as exc:  # benchmark_cloth_cupy without cupy, say
            del sys.modules[name]
            raise Skip(f"warp's {relative} cannot be loaded here: {exc}") from exc
    return module
