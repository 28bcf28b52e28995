"""Where a run came from: host, CPU, packages, commit, command line."""

from __future__ import annotations

import importlib.metadata
import platform
import socket
import subprocess
import sys
from pathlib import Path

from gpgpu.backends.host import cpu_name

PACKAGES = ("gpgpu-bench", "numpy", "pyopencl", "pocl-binary-distribution", "warp-lang", "moderngl",
            "glcontext", "jax", "jaxlib", "cupy", "cupy-cuda12x", "cupy-cuda13x", "pytest-benchmark")


def package_versions() -> dict[str, str]:
    versions = {}
    for name in PACKAGES:
        try:
            versions[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            continue
    return versions


def git_commit() -> dict[str, object]:
    root = Path(__file__).resolve().parent.parent.parent  # the work tree, when there is one
    try:
        commit = subprocess.run(["git", "rev-parse", "HEAD"], cwd=root, capture_output=True,
                                text=True, timeout=10).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=root,
                               capture_output=True, text=True, timeout=10).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return {"id": None, "dirty": None}
    return {"id": commit or None, "dirty": bool(dirty)}


def collect(argv: list[str]) -> dict[str, object]:
    return {
        "host": socket.gethostname(),
        "cpu": cpu_name(),
        "platform": platform.platform(),
        "python": sys.version.split()[0],
        "packages": package_versions(),
        "commit": git_commit(),
        "command": " ".join(["gpgpu", *argv]),
    }
