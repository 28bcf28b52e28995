"""Exceptions shared by the harness. Each carries a one-line message meant for the user."""

from __future__ import annotations


class GpgpuError(Exception):
    """Base class: anything the CLI reports as a one-line error."""


class BadInput(GpgpuError):
    """The user asked for something that does not exist; the message names what is valid."""

    def __init__(self, what: str, value: object, valid: list[str] | str):
        valid_text = valid if isinstance(valid, str) else ", ".join(valid) or "(none)"
        super().__init__(f"unknown {what} {value!r}; valid: {valid_text}")


class Skip(Exception):
    """Raised by a workload implementation when a cell cannot be expressed on a device."""

    def __init__(self, reason: str):
        super().__init__(reason)
        self.reason = reason


# The words of a skip for a package this machine lacks: installing it lifts the skip, so a resumed
# run with --retry measures such cells again (the GPU box installs warp on a later call than the
# CuPy cells that run warp's scripts).
NOT_INSTALLED = " is not installed"


def missing_package(package: str, hint: str) -> str:
    """A skip reason for a package that is not installed, with how to install it."""
    return f"{package}{NOT_INSTALLED}{hint}"


class KernelBuildError(GpgpuError):
    """A kernel failed to compile. Keeps the compiler log, the options and the source path."""

    def __init__(self, source_path: str, options: list[str] | str, log: str):
        self.source_path = str(source_path)
        self.options = options if isinstance(options, str) else " ".join(options)
        self.log = log.strip()
        first = next((ln for ln in self.log.splitlines() if "error" in ln.lower()), "")
        first = first or (self.log.splitlines() or ["(no log)"])[0]
        super().__init__(
            f"kernel build failed: {self.source_path} [{self.options}]: {first.strip()[:300]}"
        )
