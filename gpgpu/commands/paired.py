"""Paired re-measurement for `gpgpu compare --confirm` when two runs differ in their kernels tree
only (the same gpgpu package, two `--kernel-dir`s: a kernel change under test).

Rounds of whole processes, one side each, cannot see a 1.3 x change on a shared 2-core VM: a
process lands in a fast or a slow state for its whole life, and one cell's time spans about 2 x
from process to process. Here one process builds each suspect cell twice, from A's kernels and
from B's, on the same inputs and device, and times the two launches in turns (A B B A ...).
Whatever state the process is in, both sides share it, so the ratio of the two sides within the
process carries the change alone. Turns are short (TURN_MEASURE: ~30 ms a side), so the two halves
of a turn see the same stretch of the machine's time; confirm.py takes each process's ratio from
its turns (confirm._turn_ratio) and judges the rounds' ratios.

Run as `python -m gpgpu.commands.paired SPEC.json OUT.json` (confirm.py does it, from the code
both runs ran). SPEC has the cells (as stored), the two kernel dirs, the seed and the turns. OUT
maps each cell key to {"A": [...], "B": [...]}, the fastest sample of each turn, or to
{"error": "..."} for a cell that did not build or verify on a side.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

from gpgpu import plugins, workloads
from gpgpu.backends import kernelsrc
from gpgpu.harness.measure import TURN_MEASURE, MeasureConfig, fastest_in_turns, run_and_check
from gpgpu.harness.worker import InputCache, open_device
from gpgpu.workloads.spec import Cell

SIDES = ("A", "B")
DEFAULT_TURNS = 24  # turns a side in one process: A B B A A B B A ...


def measure_pairs(cells: list[dict[str, Any]], kernel_dirs: tuple[str, str], seed: int,
                  turns: int = DEFAULT_TURNS) -> dict[str, Any]:
    """{cell key: {"A": fastest per turn, "B": ...}} for the cells, both sides in this process."""
    config = MeasureConfig.from_dict(TURN_MEASURE)
    cache = InputCache(seed)
    devices: dict[str, Any] = {}
    out: dict[str, Any] = {}
    try:
        for stored in cells:
            cell = Cell(stored["workload"], stored["variant"], stored["device"], tuple(stored["params"].items()))
            if cell.device not in devices:
                devices[cell.device] = open_device(cell.device)
            out[stored["key"]] = _pair(cell, devices[cell.device], cache, kernel_dirs, turns, config)
    finally:
        for device in devices.values():
            device.close()
        kernelsrc.set_root(None)
    return out


def _pair(cell: Cell, device, cache: InputCache, kernel_dirs, turns: int, config: MeasureConfig) -> dict[str, Any]:
    workload = workloads.get(cell.workload)
    inputs, reference, _ = cache.get(workload, cell)
    launches = []
    for side, kernel_dir in zip(SIDES, kernel_dirs):
        kernelsrc.set_root(kernel_dir)  # setup reads its kernels now: each launch keeps its side's code
        try:
            launch = workload.setup_for(cell.variant, cell.backend)(cell, device, inputs)
            check = run_and_check(cell, workload, device, launch, inputs, reference)
        except Exception as exc:  # a side that does not build is this cell's answer, not the run's
            return {"error": f"{side}'s kernels: {type(exc).__name__}: {exc}"[:300]}
        if not check.ok:
            return {"error": f"{side}'s kernels do not verify: {check.detail}"[:300]}
        launches.append(launch)
    return dict(zip(SIDES, fastest_in_turns(device, *launches, turns, config)))


def main(argv: list[str]) -> int:
    spec_path, out_path = argv
    spec = json.loads(Path(spec_path).read_text())
    plugins.load()
    out = measure_pairs(spec["cells"], tuple(spec["kernel_dirs"]), spec["seed"], spec.get("turns", DEFAULT_TURNS))
    Path(out_path).write_text(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
