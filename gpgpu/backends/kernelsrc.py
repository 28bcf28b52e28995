"""Where device code lives, how defines are injected, and how Warp kernel modules are loaded.

Device code is the top-level kernels/<workload>/ folder of the work tree (<w>.cl, <w>.comp,
<w>_warp.py). An installed wheel carries the same folder as gpgpu/kernels/ (setup.py maps it), so
no generic top-level `kernels` import name is installed. Warp kernel modules are loaded from their
file, not imported by package name, so the same code works from a work tree, an editable install
and a wheel.
"""

from __future__ import annotations

import importlib.util
import re
import sys
from pathlib import Path
from types import ModuleType

_PACKAGE = Path(__file__).resolve().parent.parent  # the gpgpu package folder


def default_root() -> Path:
    installed = _PACKAGE / "kernels"  # a wheel: kernels/ mapped into the package
    return installed if installed.is_dir() else _PACKAGE.parent / "kernels"  # a work tree


_root: Path = default_root()


def set_root(path: str | Path | None) -> None:
    """Point the harness at another kernels/ tree (used to test build failures end to end)."""
    global _root
    _root = Path(path) if path else default_root()


def root() -> Path:
    return _root


def path(relative: str) -> Path:
    return _root / relative


# `#include "shared/uniform_grid.cl"` on a line of its own: a path relative to the kernels root
_INCLUDE = re.compile(r'^[ \t]*#[ \t]*include[ \t]+"([^"]+)"[ \t]*(//.*)?$')


def read(relative: str) -> str:
    """The source of kernels/<relative> with its `#include "x"` lines replaced by the text of
    kernels/x (recursively, each file once: a second include of a file is dropped), so one text is
    what the compilers get and what the build caches hash. OpenCL C and GLSL both take it: PoCL's
    include path is not the kernels root, and core GLSL has no #include. A GLSL file's `#version`
    stays first because an include line follows it in the including file."""
    return _expand(relative, set(), None)


def _expand(relative: str, seen: set[Path], including: str | None) -> str:
    file = path(relative).resolve()
    if including is not None and not file.is_file():
        raise FileNotFoundError(f'kernels/{including}: #include "{relative}": no such file {file}')
    seen.add(file)
    out = []
    for line in file.read_text().splitlines(keepends=True):
        match = _INCLUDE.match(line)
        if match is None:
            out.append(line)
            continue
        target = match.group(1)
        if path(target).resolve() in seen:
            out.append(f"// {target}: included already\n")
            continue
        text = _expand(target, seen, relative)
        out.append(f"// ---- {target} (included by {relative}) ----\n{text}")
        if not text.endswith("\n"):
            out.append("\n")
        out.append(f"// ---- end of {target} ----\n")
    return "".join(out)


def warp_module(relative: str) -> ModuleType:
    """The Warp kernel module kernels/<relative> (e.g. "reduce/reduce_warp.py"), loaded once per
    file. Its name is stable per file, so Warp's kernel cache (keyed by module) stays warm."""
    file = path(relative).resolve()
    name = "gpgpu_kernels." + relative.removesuffix(".py").replace("/", ".")
    loaded = sys.modules.get(name)
    if loaded is not None and Path(getattr(loaded, "__file__", "")).resolve() == file:
        return loaded
    spec = importlib.util.spec_from_file_location(name, file)
    if spec is None or spec.loader is None:
        raise FileNotFoundError(f"no Warp kernel module at {file}")
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module  # Warp resolves a kernel's module through sys.modules
    try:
        spec.loader.exec_module(module)
    except BaseException:
        sys.modules.pop(name, None)
        raise
    return module


def glsl_with_defines(source: str, defines: list[tuple[str, str]]) -> str:
    """GLSL needs `#version` first: the defines go right after it."""
    lines = source.splitlines()
    head = [i for i, ln in enumerate(lines) if ln.strip().startswith("#version")]
    at = head[0] + 1 if head else 0
    injected = [f"#define {k} {v}" for k, v in defines]
    if not head:
        injected.insert(0, "#version 430")
    return "\n".join(lines[:at] + injected + [f"#line {at + 1}"] + lines[at:]) + "\n"
