"""`gpgpu memory`: the memory-type study in one command. It measures the `memory` preset (the
memspace workload's device memory spaces, the transfer workload's matrix of host strategies and
the occupancy sweeps of reduce, blur and nbody, with the ceilings they are judged against) as a
normal run, or reads a stored one (`--show`), and
prints, beside the usual cell table, the transfer matrix: payload GB/s per device, strategy and
direction against size, each figure judged against its physical cap (a figure above the cap moved
no data and reads "zero-copy"), then the overlap and unified-memory rows. The report of the same
run draws the transfer curves and the occupancy curves (`gpgpu report`)."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, TextIO

from gpgpu.harness import matrix as matrix_mod
from gpgpu.harness import results, runner
from gpgpu.readout import tables
from gpgpu.readout.tables import render
from gpgpu.workloads.axes import parse_set_option
from gpgpu.workloads.transfer.curves import transfer_curves

PRESET = "memory"


def size_label(nbytes: int) -> str:
    for unit, scale in (("GiB", 2**30), ("MiB", 2**20), ("KiB", 2**10)):
        if nbytes >= scale:
            return f"{nbytes / scale:g} {unit}"
    return f"{nbytes} B"


def point_text(point: dict[str, Any]) -> str:
    if point["zero_copy"] or not point["moves_data"]:
        return "zero-copy"
    return f"{point['payload_gbps']:.3g}"


def matrix_rows(curves: dict[str, dict[str, Any]]) -> tuple[list[str], list[list[Any]]]:
    """Header and rows of the transfer matrix: one row per device and line, a column per size."""
    sizes = sorted({p["bytes"] for device in curves.values() for line in device["lines"] for p in line["points"]})
    rows = []
    for slug, device in sorted(curves.items()):
        for line in device["lines"]:
            at = {p["bytes"]: p for p in line["points"]}
            rows.append([slug, line["variant"], line["strategy"] or "-", line["direction"] or "-",
                         line["blocking"] or "-", *(point_text(at[s]) if s in at else "" for s in sizes)])
    return ["device", "variant", "strategy", "direction", "blocking", *map(size_label, sizes)], rows


def overlap_rows(curves: dict[str, dict[str, Any]]) -> list[list[Any]]:
    return [[slug, size_label(o["bytes"]), o["chunks"], o["schedule"], _ms(o["serial_s"]), _ms(o["overlapped_s"]),
             "-" if o["ratio"] is None else f"{o['ratio']:.3g}"]
            for slug, device in sorted(curves.items()) for o in device["overlap"]]


def unified_rows(curves: dict[str, dict[str, Any]]) -> list[list[Any]]:
    return [[slug, size_label(u["bytes"]), u["touch"], u.get("memory") or "-", f"{u['payload_gbps']:.3g}"]
            for slug, device in sorted(curves.items()) for u in device["unified"]]


def _ms(seconds: float | None) -> str:
    return "-" if seconds is None else f"{seconds * 1e3:.4g}"


def summary(run: dict[str, Any]) -> str:
    curves = transfer_curves(run)
    if not curves:
        return "no transfer cells in this run"
    head, rows = matrix_rows(curves)
    blocks = ["transfer matrix: payload GB/s (bytes / median time); zero-copy: above the cap, no data moved\n"
              + render(head, rows)]
    if overlap_rows(curves):
        blocks.append("overlap: upload, kernel and download in chunks, serial against overlapped\n"
                      + render(["device", "size", "chunks", "schedule", "serial ms", "overlapped ms", "ratio"],
                               overlap_rows(curves)))
    if unified_rows(curves):
        blocks.append("unified memory: first touch and migration\n"
                      + render(["device", "size", "touch", "memory", "payload GB/s"], unified_rows(curves)))
    return "\n\n".join(blocks)


def main(args, argv: list[str], out: TextIO,
         on_progress: Callable[[runner.Progress], None] | None = None) -> int:
    """Measure the memory study (or read `--show RUN`); 0 when every cell verified or was skipped."""
    if args.show:
        run = results.load(results.parse_run_ref(args.show, args.db))
    else:
        run = measure(args, argv, on_progress)
    blocks = [tables.ceilings_table(run), tables.cells_table(run), summary(run), tables.summary_line(run)]
    out.write("\n\n".join(b for b in blocks if b) + "\n")
    return 0 if all(c["status"] in ("verified", "skipped") for c in run["cells"]) else 1


def measure(args, argv: list[str], on_progress) -> dict[str, Any]:
    matrix = matrix_mod.load(args.matrix or matrix_mod.preset(PRESET))
    selection = matrix_mod.Selection(variants=args.variant, backends=args.backend,
                                     devices=args.device, overrides=dict(parse_set_option(s) for s in args.set))
    measure_settings = dict(matrix.measure)
    timeout = measure_settings.pop("timeout_s", 120.0)
    options = runner.RunOptions(database=args.db, seed=1234 if args.seed is None else args.seed,
                                measure=measure_settings, timeout_s=timeout, ceilings=not args.no_ceilings)
    run_id = runner.run(matrix, selection, options, argv, on_progress)
    return results.load(results.RunRef(results.Path(args.db), run_id))
