"""`gpgpu merge` (join databases of several machines: gpgpu/harness/merge.py) and `gpgpu machines`
(the cross-machine view of one database: per problem of one workload, the best verified cell of
each machine and device, fastest first).

Compare stays per pair of runs and judges only cells of the same device fingerprint (which names
the host), so two machines' runs never pass for a regression of one another; this table is where
machines are set side by side."""

from __future__ import annotations

from typing import Any

from gpgpu.errors import GpgpuError
from gpgpu.harness import merge as merge_mod
from gpgpu.harness.results import Results, load, RunRef
from gpgpu.readout import specs, tables
from gpgpu.readout.ceilings import cell_rate


def main_merge(sources: list[str], out: str, stream) -> int:
    merged = merge_mod.merge(sources, out)
    for source, old, new in merged.copied:
        print(f"{source}#{old} -> {out}#{new}", file=stream)
    for source, old, same in merged.already:
        print(f"{source}#{old} is already {out}#{same}: left out", file=stream)
    print(f"{len(merged.copied)} runs ({merged.cells} cells) merged into {out}", file=stream)
    return 0


def machine_of(run: dict[str, Any], cell: dict[str, Any]) -> str:
    """The host that measured the cell: its Ray node's where it has one, else its run's."""
    executor = (cell.get("detail") or {}).get("executor") or {}
    return executor.get("host") or run["provenance"].get("host") or "?"


def best_per_machine(runs: list[dict[str, Any]], workload: str) -> dict[tuple, tuple[dict, dict]]:
    """(problem state, machine, device) -> (run, its fastest verified cell of the workload)."""
    best: dict[tuple, tuple[dict, dict]] = {}
    for run in runs:
        for cell in run["cells"]:
            if cell["workload"] != workload or cell["status"] != "verified" or cell.get("median_s") is None:
                continue
            problem = specs.state(run, cell, specs.problem_axes(run, workload))
            key = (problem, machine_of(run, cell), cell["device"])
            if key not in best or cell["median_s"] < best[key][1]["median_s"]:
                best[key] = (run, cell)
    return best


def machines_table(runs: list[dict[str, Any]], workload: str) -> str:
    best = best_per_machine(runs, workload)
    if not best:
        raise GpgpuError(f"no verified cell of {workload} in these runs")
    ordered = sorted(best.items(), key=lambda kv: (kv[0][0], kv[1][1]["median_s"]))
    rows = []
    for (problem, machine, device), (run, cell) in ordered:
        rate = cell_rate(cell)
        unit = "GFLOP/s" if cell.get("traffic_kind") == "fma" else "GB/s"
        settings = specs.state(run, cell, drop=specs.problem_axes(run, workload))
        rows.append([problem, machine, device, f"{cell['variant']} {settings}".strip(),
                     f"{cell['median_s'] * 1e3:.4g}", f"{rate:.3g} {unit}" if rate else "", run["id"]])
    return tables.render(["problem", "machine", "device", "best cell", "median ms", "rate", "run"], rows,
                         wrap=(3,))


def main_machines(database: str, workload: str, stream) -> int:
    results = Results(database, readonly=True)
    try:
        ids = results.run_ids()
    finally:
        results.close()
    if not ids:
        raise GpgpuError(f"{database} holds no runs")
    runs = [load(RunRef(results.path, i)) for i in ids]
    print(machines_table(runs, workload), file=stream)
    return 0
