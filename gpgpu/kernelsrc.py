"""Where kernel sources live (kernels/<workload>/...), and how defines are injected."""

from __future__ import annotations

from pathlib import Path

_DEFAULT_ROOT = Path(__file__).resolve().parent.parent / "kernels"
_root: Path = _DEFAULT_ROOT


def set_root(path: str | Path | None) -> None:
    """Point the harness at another kernels/ tree (used to test build failures end to end)."""
    global _root
    _root = Path(path) if path else _DEFAULT_ROOT


def root() -> Path:
    return _root


def path(relative: str) -> Path:
    return _root / relative


def read(relative: str) -> str:
    return path(relative).read_text()


def glsl_with_defines(source: str, defines: list[tuple[str, str]]) -> str:
    """GLSL needs `#version` first: the defines go right after it."""
    lines = source.splitlines()
    head = [i for i, ln in enumerate(lines) if ln.strip().startswith("#version")]
    at = head[0] + 1 if head else 0
    injected = [f"#define {k} {v}" for k, v in defines]
    if not head:
        injected.insert(0, "#version 430")
    return "\n".join(lines[:at] + injected + [f"#line {at + 1}"] + lines[at:]) + "\n"
