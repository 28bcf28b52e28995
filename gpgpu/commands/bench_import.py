"""`gpgpu import FILE`: a pytest-benchmark JSON file (from `pytest benchmarks/ --benchmark-json`,
or a saved `.benchmarks/.../*.json`) as a new run of the results database.

Each benchmark of gpgpu's suites (its `extra_info` names the cell and its device) becomes one
cell timed by "wall+sync": the raw samples are the benchmark's `stats.data` when the file has
them (`--benchmark-json` always does; `--benchmark-save` only with `--benchmark-save-data`);
without them the stored statistics are kept and the cell has no samples (`compare` calls it
unknown). The ceiling cells the session measured (each benchmark's extra_info carries the one its
fraction of ceiling came from) are stored too, once each, so the run shows its ceilings and
`% ceiling` like a `gpgpu run`. Benchmarks from other suites are left out and counted."""

from __future__ import annotations

import hashlib
import json
import math
from pathlib import Path
from typing import Any

from gpgpu.errors import GpgpuError
from gpgpu.harness import provenance
from gpgpu.harness.results import Results
from gpgpu.harness.stats import Stats
from gpgpu.workloads.spec import Cell, Traffic

TIMER = "wall+sync"


def read(path: str | Path) -> dict[str, Any]:
    path = Path(path)
    if not path.is_file():
        raise GpgpuError(f"no pytest-benchmark file at {path} (write one with "
                         "`pytest benchmarks/ --benchmark-json FILE`)")
    try:
        data = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise GpgpuError(f"{path} is not JSON: {exc}") from None
    if not isinstance(data, dict) or not isinstance(data.get("benchmarks"), list):
        raise GpgpuError(f"{path} is not a pytest-benchmark file: it needs a 'benchmarks' list "
                         "(from `pytest benchmarks/ --benchmark-json FILE`)")
    return data


def stats_of(bench: dict[str, Any]) -> tuple[dict[str, float], list[float] | None]:
    """The harness's Stats fields, from the raw data when present, else from pytest-benchmark's."""
    raw = bench.get("stats") or {}
    data = raw.get("data")
    if data:
        return Stats.from_samples(data).as_dict(), [float(x) for x in data]
    median = float(raw["median"])
    iqr = float(raw.get("iqr", raw.get("q3", median) - raw.get("q1", median)))
    n = int(raw.get("rounds", 0)) or 1
    return {"n": n, "median": median, "mean": float(raw.get("mean", median)), "min": float(raw.get("min", median)),
            "max": float(raw.get("max", median)), "stdev": float(raw.get("stddev", 0.0)),
            "q25": float(raw.get("q1", median)), "q75": float(raw.get("q3", median)), "iqr": iqr,
            "rel_noise": iqr / median if median > 0 else math.inf,
            "median_rel_error": 1.2533 * (iqr / 1.349) / math.sqrt(n) / median if median > 0 else math.inf}, None


def _device(extra: dict[str, Any], machine: dict[str, Any]) -> dict[str, Any]:
    device = extra.get("device")
    if isinstance(device, dict) and {"slug", "backend", "hardware", "fingerprint"} <= set(device):
        return device
    slug = str(extra.get("device_slug") or f"{extra.get('backend', 'host')}:unknown")
    basis = json.dumps([slug, machine.get("node"), (machine.get("cpu") or {}).get("brand_raw")])
    return {"slug": slug, "backend": slug.split(":", 1)[0], "hardware": f"cpu:{machine.get('node', '?')}",
            "fingerprint": hashlib.sha1(basis.encode()).hexdigest()[:16]}


def import_file(path: str | Path, database: str | Path, argv: list[str]) -> tuple[int, int]:
    """Load the file as a new run; returns (run id, benchmarks imported)."""
    data = read(path)
    mine = [b for b in data["benchmarks"] if (b.get("extra_info") or {}).get("cell_key")]
    if not mine:
        raise GpgpuError(f"{path} holds no benchmarks of gpgpu's suites (their extra_info names the cell); "
                         "write one with `pytest benchmarks/ --benchmark-json FILE`")
    machine = data.get("machine_info") or {}
    prov = {
        "host": machine.get("node"), "cpu": (machine.get("cpu") or {}).get("brand_raw") or machine.get("processor"),
        "platform": f"{machine.get('system', '')} {machine.get('release', '')}".strip(),
        "python": machine.get("python_version"), "packages": provenance.package_versions(),
        "commit": data.get("commit_info") or {}, "command": " ".join(["gpgpu", *argv]),
        "imported_from": {"file": str(Path(path).resolve()), "tool": "pytest-benchmark",
                          "version": data.get("version"), "datetime": data.get("datetime"),
                          "left_out": [b.get("fullname") or b.get("name") for b in data["benchmarks"]
                                       if b not in mine]},
    }
    seeds = {(b["extra_info"]).get("seed") for b in mine}
    results = Results(database)
    try:
        run_id = results.start_run(prov["command"], int(next(iter(seeds)) or 0) if len(seeds) == 1 else 0,
                                   {"source": str(path), "measure": {"tool": "pytest-benchmark"}}, prov)
        for bench in mine:
            _add(results, run_id, bench, machine)
        for ceiling in _ceiling_cells(mine):
            _add_ceiling(results, run_id, ceiling)
        results.finish_run(run_id, "complete")
    finally:
        results.close()
    return run_id, len(mine)


def _add(results: Results, run_id: int, bench: dict[str, Any], machine: dict[str, Any]) -> None:
    extra = bench["extra_info"]
    device = _device(extra, machine)
    results.add_device(run_id, device)
    params = extra.get("params") or {}
    cell = Cell(str(extra.get("workload", "benchmark")), str(extra.get("variant", bench.get("name"))),
                device["slug"], tuple(params.items()))
    stats, samples = stats_of(bench)
    ok = extra.get("ok", True)
    record: dict[str, Any] = {
        "status": "verified" if ok else "failed",
        "reason": "" if ok else f"verification failed: {(extra.get('check') or {}).get('detail', '')}",
        "timer": extra.get("timer", TIMER), "stats": stats, "check": extra.get("check"),
        "benchmark": {"name": bench.get("name"), "fullname": bench.get("fullname"), "group": bench.get("group"),
                      "options": bench.get("options"), "extra_info": {k: v for k, v in extra.items() if k != "device"}},
    }
    if samples is not None:
        record["samples"] = samples
    traffic = None
    if extra.get("bytes_read") is not None:
        traffic = Traffic(int(extra["bytes_read"]), int(extra.get("bytes_written") or 0),
                          int(extra.get("flops") or 0), str(extra.get("traffic_kind", "read")))
    results.add_cell(run_id, cell, record, traffic)


def _ceiling_cells(benches: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """The distinct ceiling cells the benchmarks' fractions came from (per device and key)."""
    found: dict[tuple[str, str], dict[str, Any]] = {}
    for bench in benches:
        ceiling = (bench.get("extra_info") or {}).get("ceiling_cell")
        if isinstance(ceiling, dict) and isinstance(ceiling.get("device"), dict) and ceiling.get("stats"):
            found.setdefault((ceiling["device"].get("slug", ""), ceiling.get("cell_key", "")), ceiling)
    return list(found.values())


def _add_ceiling(results: Results, run_id: int, ceiling: dict[str, Any]) -> None:
    device = ceiling["device"]
    results.add_device(run_id, device)
    cell = Cell(str(ceiling["workload"]), str(ceiling["variant"]), device["slug"],
                tuple((ceiling.get("params") or {}).items()))
    record: dict[str, Any] = {"status": "verified", "reason": "", "timer": ceiling.get("timer") or TIMER,
                              "stats": ceiling["stats"], "launch_shape": ceiling.get("launch_shape"),
                              "benchmark": {"ceiling_of_session": True}}
    if ceiling.get("samples"):
        record["samples"] = ceiling["samples"]
    traffic = ceiling.get("traffic") or {}
    results.add_cell(run_id, cell, record, Traffic(int(traffic.get("bytes_read") or 0),
                                                   int(traffic.get("bytes_written") or 0),
                                                   int(traffic.get("flops") or 0), str(traffic.get("kind", "read"))))
