"""`gpgpu verify`: correctness only. Every variant of every workload on every available device,
checked against the NumPy float64 reference with a fresh seed each invocation (printed, so a
failure reproduces with --seed). Cells go through the runner (a worker process per device, the
per-cell timeout, a fresh worker after a crash) with the smallest timing budget: verify, one
launch, verify again, so a kernel that drifts over repetitions still fails."""

from __future__ import annotations

import secrets
import shutil
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any, TextIO

from gpgpu import workloads
from gpgpu.harness import matrix as matrix_mod
from gpgpu.harness import results, runner
from gpgpu.readout.tables import render
from gpgpu.workloads.axes import parse_set_option

# One timed launch, no warm-up, no end-to-end budget beyond its minimum of three.
MEASURE = {"warmup": 0, "min_samples": 1, "max_samples": 1, "budget_s": 0.0, "noise_target": 1.0,
           "end_to_end_budget_s": 0.0}


def fresh_seed() -> int:
    return secrets.randbelow(2**31 - 1) + 1


def counts_by_device(run: dict[str, Any]) -> dict[str, dict[str, int]]:
    """device -> {verified, failed, skipped}; a timeout or crash counts as failed."""
    out: dict[str, dict[str, int]] = {}
    for c in run["cells"]:
        row = out.setdefault(c["device"], {"verified": 0, "failed": 0, "skipped": 0})
        row[c["status"] if c["status"] in ("verified", "skipped") else "failed"] += 1
    return out


def report(run: dict[str, Any], seed: int) -> tuple[str, bool]:
    """The per-device table, every failure, and a last line with the seed; True when all passed."""
    per_device = counts_by_device(run)
    lines = [render(["device", "verified", "failed", "skipped"],
                    [[slug, c["verified"], c["failed"], c["skipped"]] for slug, c in per_device.items()])]
    failures = [c for c in run["cells"] if c["status"] not in ("verified", "skipped")]
    if failures:
        lines += ["", f"{len(failures)} failed:"]
        lines += [f"  {c['key']}: {c['status']}: {c['reason']}" for c in failures]
    total = {k: sum(c[k] for c in per_device.values()) for k in ("verified", "failed", "skipped")}
    verdict = "FAILED" if failures else "ok"
    lines += ["", (f"verify {verdict}: {total['verified']} verified, {total['failed']} failed, "
                   f"{total['skipped']} skipped on {len(per_device)} devices; seed {seed} "
                   f"(reproduce with --seed {seed})")]
    return "\n".join(lines), not failures


def main(args, argv: list[str], out: TextIO,
         on_progress: Callable[[runner.Progress], None] | None = None) -> int:
    """Run the verification matrix; 0 when every cell verified or was skipped with a reason."""
    matrix_mod.check_measure_value("--timeout", "timeout_s", args.timeout)
    seed = args.seed if args.seed is not None else fresh_seed()
    matrix = matrix_mod.load(matrix_mod.preset("quick" if args.quick else "verify"))
    for name in workloads.names():  # a workload the preset does not name yet: every variant, axis defaults
        matrix.sweeps.setdefault(name, [{}])
    selection = matrix_mod.Selection(workloads=args.workload, variants=args.variant,
                                     backends=args.backend, devices=args.device,
                                     overrides=dict(parse_set_option(s) for s in args.set))
    print(f"verify: seed {seed} (reproduce with --seed {seed})", file=out, flush=True)
    scratch = None if args.db else Path(tempfile.mkdtemp(prefix="gpgpu-verify-"))
    db = args.db or str(scratch / "verify.sqlite")
    options = runner.RunOptions(database=db, seed=seed, measure=dict(MEASURE), timeout_s=args.timeout,
                                kernel_dir=args.kernel_dir, ceilings=False)
    try:
        run_id = runner.run(matrix, selection, options, argv, on_progress)
        run = results.load(results.RunRef(Path(db), run_id))
    finally:
        if scratch is not None:
            shutil.rmtree(scratch, ignore_errors=True)
    text, ok = report(run, seed)
    print(text, file=out)
    return 0 if ok else 1
