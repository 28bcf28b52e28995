"""Tuned shapes kept between runs, per device fingerprint (device, driver, size, host), per hash of
the workload's code (its kernels, its implementation modules, its spec) and per problem: every
axis the tune held fixed. An entry keeps the fastest point, the tie set and every verified point's
median, so `gpgpu run --set group=tuned` takes the fastest point that agrees with the axes the run
gives explicitly. Modelled on harness/ceiling_cache.py; unlike the ceilings, no expiry: a tuned
shape goes stale with the code or the driver, which the key already holds."""

from __future__ import annotations

import hashlib
import json
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

from gpgpu import workloads
from gpgpu.backends import kernelsrc
from gpgpu.backends.base import cache_dir
from gpgpu.errors import GpgpuError
from gpgpu.workloads.axes import format_state

TUNED = "tuned"  # the --set value that asks for the cached shape


def code_hash(workload: str) -> str:
    """Changes when the workload's kernels (includes expanded), its Python implementations or its
    spec change: any of them can move the fastest shape."""
    spec = workloads.get(workload)
    parts = [json.dumps(spec.summary(), sort_keys=True)]
    kernels = kernelsrc.path(workload)
    if kernels.is_dir():
        for path in sorted(p for p in kernels.glob("*") if p.is_file()):
            relative = f"{workload}/{path.name}"
            parts.append(kernelsrc.read(relative) if path.suffix in (".cl", ".comp") else path.read_text())
    module = Path(__import__(type(spec).__module__, fromlist=["_"]).__file__)
    sources = sorted(module.parent.glob("*.py")) if module.name == "__init__.py" else [module]  # a plugin's file
    for path in sources:
        parts.append(path.read_text())
    return hashlib.sha256("\n".join(parts).encode()).hexdigest()[:16]


def _path(fingerprint: str) -> Path:
    return cache_dir("tuned") / f"{fingerprint}.json"


def _load(fingerprint: str) -> dict[str, Any]:
    try:
        return json.loads(_path(fingerprint).read_text())
    except (OSError, ValueError):
        return {}


def entry_key(workload: str, variant: str, code: str, fixed: dict[str, Any]) -> str:
    return f"{workload}/{variant}@{code}|{json.dumps(fixed, sort_keys=True)}"


def store(fingerprint: str, slug: str, space, best: dict[str, Any], ties: list[dict[str, Any]],
          points: list[dict[str, Any]], source: str) -> str:
    """Keep a tune's result; `points` are {"point": ..., "median_s": ...} of every verified point.
    Returns the cache file's path."""
    entry = {"workload": space.workload, "variant": space.variant, "slug": slug, "searched": list(space.axes),
             "fixed": space.fixed, "best": best, "ties": ties, "points": points, "source": source,
             "tuned_at": datetime.now(timezone.utc).isoformat(timespec="seconds")}
    data = _load(fingerprint)
    data.setdefault("entries", {})[entry_key(space.workload, space.variant, code_hash(space.workload),
                                             space.fixed)] = entry
    path = _path(fingerprint)
    path.write_text(json.dumps(data, indent=1, default=str))
    return str(path)


def entries(fingerprint: str, workload: str, variant: str) -> list[dict[str, Any]]:
    """This code's entries for the workload's variant on the device."""
    prefix = f"{workload}/{variant}@{code_hash(workload)}|"
    return [e for k, e in _load(fingerprint).get("entries", {}).items() if k.startswith(prefix)]


def resolve(spec, variant: str, slug: str, state: dict[str, Any], fingerprint: str | None) -> dict[str, Any]:
    """`state` with every `tuned` value replaced by the cached fastest point that agrees with the
    state's other axes; a one-line error saying what to tune when there is none."""
    wanted = [name for name, value in state.items() if value == TUNED]
    if not wanted:
        return state
    fingerprint = fingerprint or current_fingerprint(slug)
    candidates = entries(fingerprint, spec.name, variant)
    for entry in candidates:
        if not set(wanted) <= set(entry["searched"]):
            continue
        if any(state.get(name) != value for name, value in entry["fixed"].items()):
            continue
        point = _fastest_agreeing(entry, state, wanted)
        if point is not None:
            return {**state, **{name: point[name] for name in wanted}}
    given = format_state(spec.axes, {k: v for k, v in state.items() if v != TUNED})
    held = "; ".join(format_state(spec.axes, e["fixed"]) for e in candidates) or "none for this code"
    raise GpgpuError(f"no tuned {', '.join(wanted)} for {spec.name}/{variant} on {slug} at {given} (tuned here: "
                     f"{held}); run `gpgpu tune {spec.name} --variant {variant} --device {slug}` with these axes")


def _fastest_agreeing(entry: dict[str, Any], state: dict[str, Any], wanted: list[str]) -> dict | None:
    """The fastest verified point whose searched axes not asked for match the state's values."""
    given = {name: state[name] for name in entry["searched"] if name not in wanted}
    agreeing = [p for p in entry["points"] if all(p["point"].get(k) == v for k, v in given.items())]
    return min(agreeing, key=lambda p: p["median_s"])["point"] if agreeing else None


_FINGERPRINTS: dict[str, str] = {}


def current_fingerprint(slug: str) -> str:
    """The device's fingerprint now (a discovery, once per process), for callers that know only
    the slug: the matrix expansion, until the plan passes the fingerprints it holds."""
    if not _FINGERPRINTS:
        from gpgpu.harness import runner

        _FINGERPRINTS.update({d["slug"]: d["fingerprint"] for d in runner.available_devices(runner.discover())})
    if slug not in _FINGERPRINTS:
        raise GpgpuError(f"--set ...=tuned: device {slug} is not present here")
    return _FINGERPRINTS[slug]
