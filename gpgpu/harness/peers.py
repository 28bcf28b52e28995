"""Peer measurements of a device's peaks, beside the suite's own ceilings: clpeak (Debian's
`clpeak`, where installed) on every OpenCL device. `gpgpu devices --peers` runs it; the figures
are kept in the ceiling cache under the device's fingerprint, and every later run stores them
with the device (readout: the ceilings table's clpeak column).

clpeak goes through the system's OpenCL ICD loader, which does not know the PoCL that the
pyopencl wheel carries: a private vendors folder lists every ICD pyopencl itself can see, with
absolute library paths, and clpeak runs with OCL_ICD_VENDORS pointing there."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import tempfile
import time
from pathlib import Path
from typing import Any

from gpgpu.harness import ceiling_cache

CLPEAK_TIMEOUT_S = 900
SECTIONS = {"Global memory bandwidth (GBPS)": "read_gbps", "Single-precision compute (GFLOPS)": "fma_gflops"}


def clpeak_available() -> str | None:
    """None when clpeak can run here, else the reason."""
    return None if shutil.which("clpeak") else "clpeak is not installed (Debian: apt-get install clpeak)"


def vendor_dirs() -> list[Path]:
    """Where ICD files may be: OCL_ICD_VENDORS, the system's, and the pyopencl wheel's own."""
    dirs = [Path(os.environ["OCL_ICD_VENDORS"])] if os.environ.get("OCL_ICD_VENDORS") else []
    dirs.append(Path("/etc/OpenCL/vendors"))
    try:
        import pyopencl

        dirs.append(Path(pyopencl.__file__).parent / ".libs")
    except ImportError:
        pass
    return [d for d in dirs if d.is_dir()]


def icd_library(folder: Path, library: str) -> str | None:
    """What an ICD file's library name means outside its folder: a name beside the file (the
    pyopencl wheel's `libpocl-*.so`) is made absolute; another bare name (Debian's
    `libpocl.so.2.10.0`) is left to the dynamic loader's search path; None for a path that does not exist."""
    path = Path(library) if Path(library).is_absolute() else folder / library
    if path.exists():
        return str(path)
    return library if "/" not in library else None


def private_vendors(target: Path) -> Path:
    """A vendors folder with every ICD pyopencl can see, each naming a library clpeak can load."""
    target.mkdir(parents=True, exist_ok=True)
    for folder in vendor_dirs():
        for icd in folder.glob("*.icd"):
            library = icd_library(folder, icd.read_text().strip())
            if library:
                (target / f"{folder.name}-{icd.name}").write_text(library)
    return target


def parse(text: str) -> list[dict[str, Any]]:
    """clpeak's report -> [{platform, device, read_gbps, fma_gflops}] (the best vector width of each)."""
    found: list[dict[str, Any]] = []
    platform = section = None
    for line in text.splitlines():
        stripped = line.strip()
        if stripped.startswith("Platform:"):
            platform = stripped.split(":", 1)[1].strip()
        elif stripped.startswith("Device:"):
            found.append({"platform": platform, "device": stripped.split(":", 1)[1].strip()})
            section = None
        elif stripped in SECTIONS:
            section = SECTIONS[stripped]
        elif section and found and (m := re.match(r"(float\d*)\s*:\s*([\d.]+)", stripped)):
            found[-1][section] = max(found[-1].get(section, 0.0), float(m.group(2)))
            found[-1].setdefault(f"{section}_widths", {})[m.group(1)] = float(m.group(2))
        elif stripped and not stripped[0].isdigit() and ":" not in stripped:
            section = None
    return found


def run_clpeak() -> str:
    with tempfile.TemporaryDirectory(prefix="gpgpu-clpeak-") as scratch:
        vendors = private_vendors(Path(scratch) / "vendors")
        result = subprocess.run(["clpeak", "--global-bandwidth", "--compute-sp"], capture_output=True, text=True,
                                timeout=CLPEAK_TIMEOUT_S, env={**os.environ, "OCL_ICD_VENDORS": str(vendors)})
    return result.stdout


def measure_clpeak(devices: list[dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """slug -> clpeak's figures for each OpenCL device it reports, kept in the ceiling cache."""
    opencl = [d for d in devices if d["backend"] == "opencl"]
    if not opencl or clpeak_available():
        return {}
    started = time.time()
    reports = parse(run_clpeak())
    out = {}
    for info in opencl:
        platform = (info.get("features") or {}).get("platform", "")
        match = next((r for r in reports if r["device"] == info["name"] and (r["platform"] or "") == platform), None)
        if match is None:
            continue
        figures = {k: v for k, v in match.items() if k not in ("platform", "device")}
        figures.update(measured_at_s=started, tool="clpeak --global-bandwidth --compute-sp")
        ceiling_cache.store_peer(info["fingerprint"], "clpeak", figures)
        out[info["slug"]] = figures
    return out
