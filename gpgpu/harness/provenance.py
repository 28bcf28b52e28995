"""Where a run came from: host, CPU, packages, commit (with the uncommitted patch), the code's
fingerprint, command line. The fingerprint and patch let `gpgpu compare --confirm` tell whether
two runs ran the same code and rebuild a run's code to measure it again."""

from __future__ import annotations

import hashlib
import importlib.metadata
import platform
import socket
import subprocess
import sys
from pathlib import Path

from gpgpu.backends import kernelsrc
from gpgpu.backends.host import cpu_name

PATCH_LIMIT = 2 * 2**20  # a larger uncommitted diff is not stored (its run's code cannot be rebuilt)

PACKAGES = ("gpgpu-bench", "numpy", "scipy", "pyopencl", "pocl-binary-distribution", "warp-lang", "moderngl",
            "glcontext", "jax", "jaxlib", "cupy", "cupy-cuda12x", "cupy-cuda13x", "opencv-python",
            "opencv-python-headless", "OpenImageIO", "imageio", "matplotlib", "rich", "pytest-benchmark")


def package_versions() -> dict[str, str]:
    versions = {}
    for name in PACKAGES:
        try:
            versions[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            continue
    return versions


PACKAGE = Path(__file__).resolve().parent.parent  # the gpgpu package folder


def git_commit() -> dict[str, object]:
    """HEAD of the work tree the package runs from, whether tracked files differ from it, and
    their diff (`git diff HEAD`) when they do and it is not too large."""
    root = PACKAGE.parent  # the work tree, when there is one
    try:
        commit = _git(root, "rev-parse", "HEAD").strip()
        dirty = _git(root, "status", "--porcelain", "--untracked-files=no").strip()
        patch = _git(root, "diff", "HEAD", "--binary") if dirty else ""
    except (OSError, subprocess.SubprocessError):
        return {"id": None, "dirty": None}
    out: dict[str, object] = {"id": commit or None, "dirty": bool(dirty)}
    if dirty and len(patch) <= PATCH_LIMIT:
        out["patch"] = patch
    return out


def _git(root: Path, *args: str) -> str:
    return subprocess.run(["git", *args], cwd=root, capture_output=True, text=True, timeout=10,
                          check=False).stdout


def code_fingerprint(package: Path = PACKAGE, kernels: Path | None = None) -> str:
    """A hash of the code a run executes: the gpgpu package's Python files and every file of the
    kernels tree, by path relative to each and content. Two runs with the same fingerprint ran the
    same code, whatever git says (an installed wheel, an uncommitted change)."""
    kernels = kernels if kernels is not None else kernelsrc.root()
    digest = hashlib.sha256()
    for prefix, top, pattern in (("gpgpu", package, "*.py"), ("kernels", kernels, "*")):
        for file in sorted(p for p in top.rglob(pattern) if p.is_file() and "__pycache__" not in p.parts
                           and not (prefix == "gpgpu" and p.relative_to(top).parts[0] in ("kernels", "presets"))):
            digest.update(f"{prefix}/{file.relative_to(top).as_posix()}\0".encode())
            digest.update(file.read_bytes())
    return digest.hexdigest()[:16]


def code_identity(kernels: Path, explicit: bool) -> dict[str, str]:
    """The fingerprint, and the kernels tree only when it was named (--kernel-dir): the default
    tree is wherever the package runs from, which another checkout resolves for itself."""
    identity = {"fingerprint": code_fingerprint(kernels=kernels)}
    if explicit:
        identity["kernel_dir"] = str(kernels)
    return identity


def collect(argv: list[str], kernel_dir: str | None = None) -> dict[str, object]:
    kernels = Path(kernel_dir).resolve() if kernel_dir else kernelsrc.default_root()
    return {
        "host": socket.gethostname(),
        "cpu": cpu_name(),
        "platform": platform.platform(),
        "python": sys.version.split()[0],
        "packages": package_versions(),
        "commit": git_commit(),
        "code": code_identity(kernels, explicit=bool(kernel_dir)),
        "command": " ".join(["gpgpu", *argv]),
    }
