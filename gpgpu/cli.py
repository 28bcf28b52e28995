"""`gpgpu devices | run | show`: the command line. Errors print as one line and exit 2."""

from __future__ import annotations

import argparse
import json
import os
import sys
from typing import Any

from gpgpu import plugins
from gpgpu.errors import GpgpuError
from gpgpu.harness import matrix as matrix_mod
from gpgpu.harness import results, runner
from gpgpu.readout import tables
from gpgpu.workloads.axes import parse_set_option

EXIT_USAGE = 2


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "command", None):
        parser.print_help()
        return EXIT_USAGE
    try:
        plugins.load()
        return args.func(args, argv)
    except GpgpuError as exc:
        print(f"gpgpu: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("gpgpu: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # `gpgpu show | head`: the reader left; nothing is wrong
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())  # no second error at exit
        return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="gpgpu", description=__doc__)
    sub = parser.add_subparsers(dest="command")

    devices = sub.add_parser("devices", help="list every backend and device with its limits")
    devices.add_argument("--json", action="store_true")
    devices.add_argument("--peers", action="store_true",
                         help="also run clpeak on the OpenCL devices and keep its figures beside the ceilings")
    devices.set_defaults(func=cmd_devices)

    run = sub.add_parser("run", help="measure a benchmark matrix")
    source = run.add_mutually_exclusive_group()
    source.add_argument("--quick", action="store_true", help="the quick preset (benchmarks/presets/quick.toml)")
    source.add_argument("--matrix", help="a matrix file, or a preset name (quick, cpu, gpu, gpu-headline, ...)")
    run.add_argument("--workload", action="append", default=[], help="only this workload (repeatable)")
    run.add_argument("--variant", action="append", default=[], help="only this variant (repeatable)")
    run.add_argument("--backend", action="append", default=[], help="only this backend (repeatable)")
    run.add_argument("--device", action="append", default=[], help="only this device slug or prefix")
    run.add_argument("--set", action="append", default=[], metavar="AXIS=V1,V2",
                     help="override an axis in every sweep")
    run.add_argument("--db", default=None, help=f"results database (default {results.DEFAULT_DB})")
    run.add_argument("--seed", type=int, default=None, help="input seed (default 1234)")
    run.add_argument("--timeout", type=float, default=None, help="per-cell timeout in seconds")
    run.add_argument("--budget", type=float, default=None, help="timing budget per cell in seconds")
    run.add_argument("--retry", action="store_true",
                     help="with --resume: measure again the cells that crashed or timed out, and those skipped "
                          "for a package that was not installed")
    run.add_argument("--resume", nargs="?", const="latest", default=None, metavar="RUN",
                     help="continue an interrupted run, skipping the cells it already holds")
    run.add_argument("--no-ceilings", action="store_true", help="skip the per-device ceilings")
    run.add_argument("--peers", action="store_true",
                     help="run clpeak on the OpenCL devices first: its figures go beside the ceilings")
    run.add_argument("--fresh-ceilings", action="store_true",
                     help="measure the ceilings even where the cache (a week, per device and driver) has them")
    run.add_argument("--kernel-dir", default=None, help=argparse.SUPPRESS)  # tests: broken kernels
    run.add_argument("--json", action="store_true")
    run.add_argument("--parallel", default="auto", choices=("auto", "none", "all"),
                     help="devices on different hardware side by side (auto), one at a time (none), or all at once "
                          "even on shared hardware (all: warned in the provenance)")
    run.add_argument("--executor", default="local", choices=("local", "ray"), help="who measures the cells")
    run.add_argument("--address", default=None, help="with --executor ray: the cluster (default: a Ray of this host)")
    run.set_defaults(func=cmd_run)

    show = sub.add_parser("show", help="print a stored run")
    show.add_argument("run", nargs="?", default="latest", help="latest[:run|import|verify] | id | file.sqlite[#id]")
    show.add_argument("--db", default=None)
    show.add_argument("--ceilings", action="store_true", help="also list every ceiling cell")
    show.add_argument("--json", action="store_true")
    show.set_defaults(func=cmd_show)

    report = sub.add_parser("report", help="write a stored run as one HTML file and Markdown + PNGs")
    report.add_argument("run", nargs="?", default="latest", help="latest[:run|import|verify] | id | file.sqlite[#id]")
    report.add_argument("--baseline", default=None, metavar="RUN", help="add a median-ratio table against RUN")
    report.add_argument("--db", default=None)
    report.add_argument("--out", default=None, help="output folder (default reports/<database>-run<id>)")
    report.add_argument("--strip", action="append", default=[], metavar="DIR",
                        help="add the strip of frames of a `gpgpu simulate --out DIR` folder (repeatable)")
    report.set_defaults(func=cmd_report)

    blur = sub.add_parser("blur", help="blur a real image (any format OpenImageIO reads)")
    blur.add_argument("input")
    blur.add_argument("output")
    blur.add_argument("--sigma", type=float, required=True, help="radius = ceil(3 sigma), at most 32")
    blur.add_argument("--backend", default=None,
                      help="opencl, glsl or warp (default: the first of them available here)")
    blur.add_argument("--variant", default="separable-local")
    blur.add_argument("--device", default=None, help="device slug (default: the backend's first)")
    blur.add_argument("--keep-unverified", action="store_true",
                      help="write the output even when it fails the check against NumPy float64")
    blur.set_defaults(func=cmd_blur)

    simulate = sub.add_parser("simulate", help="step a simulation workload on a device and render its frames (PNG)")
    simulate.add_argument("workload", help="a workload with a simulation (gpgpu/workloads/<w>/simulation.py)")
    simulate.add_argument("--frames", type=int, required=True, help="frames to write (frame 0: the initial state)")
    simulate.add_argument("--out", required=True, metavar="DIR",
                          help="writes DIR/frame_0000.png ..., strip.png, simulate.json, simulate.html and .md")
    simulate.add_argument("--backend", default=None, help="a kernel backend (default: the first available)")
    simulate.add_argument("--device", default=None, help="device slug or prefix (default: the backend's first)")
    simulate.add_argument("--variant", default=None, help="default: the workload's first kernel variant")
    simulate.add_argument("--set", action="append", default=[], metavar="AXIS=V", help="one value of an axis")
    simulate.add_argument("--steps-per-frame", type=int, default=1, metavar="K")
    simulate.add_argument("--size", default="640x480", metavar="WxH", help="frame size in pixels (default 640x480)")
    simulate.add_argument("--seed", type=int, default=None, help="the simulation's seed (default 1234)")
    simulate.add_argument("--render-context", default="auto", choices=("auto", "shared", "own"),
                          help="render in the GLSL device's GL context (shared; auto does for glsl) or in one "
                               "of the renderer's own")
    simulate.set_defaults(func=cmd_simulate)

    from gpgpu.commands import tune as tune_command  # argparse only; optuna is imported when it runs

    tune = sub.add_parser("tune", help="search a variant's launch axes; print the shapes tied with the fastest")
    tune_command.add_arguments(tune)
    tune.set_defaults(func=cmd_tune)

    memory = sub.add_parser("memory", help="the memory-type study: memory spaces and the transfer matrix")
    memory.add_argument("--matrix", default=None, help="a matrix file or preset (default: the memory preset)")
    memory.add_argument("--show", default=None, metavar="RUN", help="print the tables of a stored run instead")
    memory.add_argument("--variant", action="append", default=[], help="only this variant (repeatable)")
    memory.add_argument("--backend", action="append", default=[], help="only this backend (repeatable)")
    memory.add_argument("--device", action="append", default=[], help="only this device slug or prefix")
    memory.add_argument("--set", action="append", default=[], metavar="AXIS=V1,V2", help="override an axis")
    memory.add_argument("--no-ceilings", action="store_true", help="skip the ceilings (no %% of roof)")
    memory.add_argument("--db", default=None, help=f"results database (default {results.DEFAULT_DB})")
    memory.add_argument("--seed", type=int, default=None)
    memory.set_defaults(func=cmd_memory)

    interop = sub.add_parser("interop", help="measure the hand-offs between the APIs beside their staged copies")
    interop.add_argument("--matrix", default=None, help="a matrix file or preset (default: built-in sweeps)")
    interop.add_argument("--variant", action="append", default=[], help="only this path (repeatable)")
    interop.add_argument("--backend", action="append", default=[], help="only this backend (repeatable)")
    interop.add_argument("--device", action="append", default=[], help="only this device slug or prefix")
    interop.add_argument("--set", action="append", default=[], metavar="AXIS=V1,V2", help="override an axis")
    interop.add_argument("--db", default=None, help=f"results database (default {results.DEFAULT_DB})")
    interop.add_argument("--seed", type=int, default=None)
    interop.add_argument("--budget", type=float, default=None, help="timing budget per cell in seconds")
    interop.add_argument("--timeout", type=float, default=None, help="per-cell timeout in seconds")
    interop.set_defaults(func=cmd_interop)

    compare = sub.add_parser("compare", help="compare two runs cell by cell, noise-aware (for CI)")
    compare.add_argument("a", metavar="A", help="the baseline run: latest[:run|import|verify] | id | file.sqlite[#id]")
    compare.add_argument("b", metavar="B", nargs="?", default="latest",
                         help="the run judged (default latest; latest:run skips imported runs)")
    compare.add_argument("--fail-on", default=None, metavar="slower:N%",
                         help="exit 1 when a cell is slower by more than N%% or newly failed")
    compare.add_argument("--confirm", nargs="?", type=int, const=5, default=None, metavar="ROUNDS",
                         help="measure the suspect cells again, A's code and B's in turns (ROUNDS processes "
                              "a side, default 5), and keep a verdict only if every round agrees")
    compare.add_argument("--db", default=None)
    compare.add_argument("--all", action="store_true", help="also list the cells that are the same")
    compare.add_argument("--json", action="store_true")
    compare.set_defaults(func=cmd_compare)

    verify = sub.add_parser("verify", help="check every variant on every device against NumPy (fresh seed)")
    verify.add_argument("--quick", action="store_true", help="the quick preset's cells (small sizes)")
    verify.add_argument("--workload", action="append", default=[], help="only this workload (repeatable)")
    verify.add_argument("--variant", action="append", default=[], help="only this variant (repeatable)")
    verify.add_argument("--backend", action="append", default=[], help="only this backend (repeatable)")
    verify.add_argument("--device", action="append", default=[], help="only this device slug or prefix")
    verify.add_argument("--set", action="append", default=[], metavar="AXIS=V1,V2")
    verify.add_argument("--seed", type=int, default=None, help="reproduce a run (default: a fresh seed)")
    verify.add_argument("--db", default=None, help="keep the cells in this database (default: a temporary one)")
    verify.add_argument("--timeout", type=float, default=120.0, help="per-cell timeout in seconds")
    verify.add_argument("--kernel-dir", default=None, help=argparse.SUPPRESS)  # tests: broken kernels
    verify.set_defaults(func=cmd_verify)

    export = sub.add_parser("export", help="write a stored run as JSON or CSV")
    export.add_argument("run", nargs="?", default="latest", help="latest[:run|import|verify] | id | file.sqlite[#id]")
    export.add_argument("--format", default="json", help="json (cells and provenance) or csv (cells)")
    export.add_argument("--out", default=None, help="output file (default: standard output)")
    export.add_argument("--db", default=None)
    export.set_defaults(func=cmd_export)

    merge = sub.add_parser("merge", help="join results databases of several machines (each run kept whole)")
    merge.add_argument("sources", nargs="+", metavar="DB")
    merge.add_argument("--out", required=True, metavar="DB")
    merge.set_defaults(func=cmd_merge)

    machines = sub.add_parser("machines", help="one workload's best cell per machine and device, over a database")
    machines.add_argument("database")
    machines.add_argument("--workload", required=True)
    machines.set_defaults(func=cmd_machines)

    ray_node = sub.add_parser("ray-node", help="print (or run) the `ray start` line advertising this machine's devices")
    ray_node.add_argument("--address", default=None, help="the head to join (default: start a head)")
    ray_node.add_argument("--start", action="store_true", help="run it")
    ray_node.add_argument("--json", action="store_true", help="print the resources only")
    ray_node.set_defaults(func=cmd_ray_node)

    imp = sub.add_parser("import", help="load a pytest-benchmark JSON file as a new run")
    imp.add_argument("file", help="the file `pytest benchmarks/ --benchmark-json FILE` wrote")
    imp.add_argument("--db", default=None)
    imp.set_defaults(func=cmd_import)
    return parser


def default_db(args) -> str:
    return args.db or os.environ.get("GPGPU_DB") or str(results.DEFAULT_DB)


def cmd_devices(args, argv) -> int:
    found = runner.discover()
    measured = {}
    if args.peers:
        from gpgpu.harness import peers

        reason = peers.clpeak_available()
        if reason:
            raise GpgpuError(f"--peers: {reason}")
        measured = peers.measure_clpeak(runner.available_devices(found))
    if args.json:
        print(json.dumps({**found, "peers": measured} if args.peers else found, indent=2, default=str))
        return 0
    print(tables.devices_table(found))
    if args.peers:
        print()
        print(tables.peers_table(measured))
    return 0


# what a resumed run takes from its stored plan, so naming it again could only contradict it
RESUME_CONFLICTS = (("quick", "--quick"), ("matrix", "--matrix"), ("workload", "--workload"), ("variant", "--variant"),
                    ("backend", "--backend"), ("set", "--set"), ("seed", "--seed"), ("budget", "--budget"),
                    ("no_ceilings", "--no-ceilings"))


def cmd_run(args, argv) -> int:
    if args.resume:
        given = [flag for name, flag in RESUME_CONFLICTS if getattr(args, name)]
        if given:
            raise GpgpuError(f"--resume replays the run's stored matrix, filters and settings; {', '.join(given)} "
                             "would contradict them (drop them to resume, or start a new run; --device adds a device)")
    elif args.retry:
        raise GpgpuError("--retry measures again the crashed and timed-out cells of a run: use it with --resume")
    path = args.matrix or matrix_mod.preset("quick")
    matrix = matrix_mod.load(path)
    selection = matrix_mod.Selection(workloads=args.workload, variants=args.variant,
                                     backends=args.backend, devices=args.device,
                                     overrides=dict(parse_set_option(s) for s in args.set))
    measure = dict(matrix.measure)
    if args.budget is not None:
        measure["budget_s"] = matrix_mod.check_measure_value("--budget", "budget_s", args.budget)
    if args.timeout is not None:
        matrix_mod.check_measure_value("--timeout", "timeout_s", args.timeout)
    timeout = args.timeout if args.timeout is not None else measure.pop("timeout_s", 120.0)
    measure.pop("timeout_s", None)
    db = default_db(args)
    resume = _resume_id(args.resume, db) if args.resume else None
    if resume is not None and args.retry:
        again = results.Results(db)
        try:
            print(f"gpgpu: measuring {again.forget_cells(resume, ('crashed', 'timeout'))} crashed or timed-out cells "
                  f"and {again.forget_missing_package_skips(resume)} skipped for a missing package "
                  f"of run {resume} again", file=sys.stderr)
        finally:
            again.close()
    options = runner.RunOptions(database=db, seed=1234 if args.seed is None else args.seed, measure=measure,
                                timeout_s=timeout,
                                kernel_dir=args.kernel_dir, resume=resume, ceilings=not args.no_ceilings,
                                fresh_ceilings=args.fresh_ceilings, executor=args.executor, parallel=args.parallel,
                                address=args.address)
    if args.peers:
        from gpgpu.harness import peers

        reason = peers.clpeak_available()
        if reason:
            raise GpgpuError(f"--peers: {reason}")
        peers.measure_clpeak(runner.available_devices(runner.discover()))
    bar = ProgressBar(sys.stderr, enabled=not args.json)
    try:
        run_id = runner.run(matrix, selection, options, argv, bar.update)
    except KeyboardInterrupt:
        bar.close()
        print(f"gpgpu: interrupted; measured cells are kept in {db} (continue with --resume)", file=sys.stderr)
        return 130
    bar.close()
    return _print_run(results.load(results.RunRef(results.Path(db), run_id)), args.json, False)


def _resume_id(text: str, db: str) -> int:
    run = results.load(results.parse_run_ref(text, db))
    return int(run["id"])


def load_named(text: str, db: str) -> dict[str, Any]:
    """The run RUN names; where it says latest[:KIND], stderr says which run that was, so a
    comparison after an import never compares other runs than the user thinks."""
    ref = results.parse_run_ref(text, db)
    run = results.load(ref)
    if ref.run_id is None:
        print(f"gpgpu: {text.strip()} is {results.describe(run)}", file=sys.stderr)
    return run


def cmd_show(args, argv) -> int:
    run = load_named(args.run, default_db(args))
    return _print_run(run, args.json, args.ceilings)


def cmd_report(args, argv) -> int:
    from gpgpu.readout.report import build_report

    for named in filter(None, (args.run, args.baseline)):
        load_named(str(named), default_db(args))  # says which run a `latest` is
    paths = build_report(default_db(args), args.run, args.out, baseline=args.baseline, strips=tuple(args.strip))
    print(f"{paths.html}\n{paths.markdown} (+ {len(paths.images)} PNG)")
    return 0


def cmd_blur(args, argv) -> int:
    from gpgpu.commands import blur_image
    from gpgpu.workloads import imageio

    blur_image.weights_for(args.sigma)  # a bad --sigma fails before the image is read
    picture = imageio.read(args.input, stored=True)
    device = blur_image.open_device(args.backend, args.device)
    pixels, checks = blur_image.blur_picture(picture.pixels, args.sigma, device, args.variant)
    verified = all(c.ok for c in checks)
    h, w, channels = picture.pixels.shape
    summary = (f"{w}x{h}x{channels} {picture.format}, sigma {args.sigma}, {args.variant} on {device.info.slug}: "
               f"{'verified' if verified else 'FAILED'} against NumPy float64 "
               f"({blur_image.error_text(checks, picture.format)})")
    if not verified and not args.keep_unverified:
        print(f"gpgpu: error: {args.input}: {summary}; {args.output} not written (--keep-unverified writes it)",
              file=sys.stderr)
        return 1
    imageio.write(args.output, imageio.Picture(pixels, picture.channel_names, picture.format,
                                               picture.alpha_channel))
    print(f"{args.output}: {summary}")
    return 0 if verified else 1


def cmd_simulate(args, argv) -> int:
    from gpgpu.commands import simulate

    return simulate.main(args, argv, sys.stdout, sys.stderr)


def cmd_merge(args, argv) -> int:
    from gpgpu.commands import merge

    return merge.main_merge(args.sources, args.out, sys.stdout)


def cmd_machines(args, argv) -> int:
    from gpgpu.commands import merge

    return merge.main_machines(args.database, args.workload, sys.stdout)


def cmd_ray_node(args, argv) -> int:
    from gpgpu.harness.executors import ray_node

    return ray_node.main(args.address, args.start, args.json, sys.stdout)


def with_progress(command, args, argv) -> int:
    """Run a command module's main(args, argv, out, on_progress) with the progress bar and the
    database GPGPU_DB names (the run-like subcommands: tune, memory, interop)."""
    args.db = default_db(args)
    bar = ProgressBar(sys.stderr)
    try:
        return command.main(args, argv, sys.stdout, bar.update)
    finally:
        bar.close()


def cmd_tune(args, argv) -> int:
    from gpgpu.commands import tune

    return with_progress(tune, args, argv)


def cmd_memory(args, argv) -> int:
    from gpgpu.commands import memory

    return with_progress(memory, args, argv)


def cmd_interop(args, argv) -> int:
    from gpgpu.commands import interop

    return with_progress(interop, args, argv)


def cmd_compare(args, argv) -> int:
    from gpgpu.readout import compare

    threshold = compare.parse_fail_on(args.fail_on) if args.fail_on is not None else compare.DEFAULT_THRESHOLD
    run_a = load_named(args.a, default_db(args))
    run_b = load_named(args.b, default_db(args))
    rows = compare.compare_runs(run_a, run_b, threshold)
    if args.confirm is not None:
        from gpgpu.commands import confirm

        if args.confirm < 1:
            raise GpgpuError(f"--confirm takes a number of rounds >= 1; got {args.confirm}")
        rows = confirm.confirm(rows, run_a, run_b, threshold, args.confirm,
                               on_progress=lambda text: print(f"confirm: {text}", file=sys.stderr))
    bad = compare.regressions(rows)
    if args.json:
        print(json.dumps({"a": run_a["id"], "b": run_b["id"], "threshold": threshold,
                          "counts": compare.counts(rows), "cells": [r.as_dict() for r in rows]}, indent=1))
    else:
        print(compare.table(rows, args.all))
        print()
        print(compare.summary_line(rows, run_a, run_b, threshold))
    return 1 if args.fail_on is not None and bad else 0


def cmd_verify(args, argv) -> int:
    from gpgpu.commands import verify

    bar = ProgressBar(sys.stderr)
    try:
        return verify.main(args, argv, sys.stdout, bar.update)
    finally:
        bar.close()


def cmd_export(args, argv) -> int:
    from gpgpu.commands import export

    run = load_named(args.run, default_db(args))
    text = export.render(run, args.format)
    if args.out:
        export.write(text, args.out)
        print(f"run {run['id']}: {len(run['cells'])} cells written to {args.out} ({args.format})", file=sys.stderr)
    else:
        sys.stdout.write(text)
    return 0


def cmd_import(args, argv) -> int:
    from gpgpu.commands import bench_import

    db = default_db(args)
    run_id, n = bench_import.import_file(args.file, db, argv)
    print(f"imported {n} benchmarks from {args.file} as run {run_id} in {db}")
    return 0


def _print_run(run: dict[str, Any], as_json: bool, include_ceilings: bool) -> int:
    if as_json:
        from gpgpu.readout.ceilings import with_fractions

        print(json.dumps({**run, "cells": with_fractions(run)}, indent=1, default=str))
        return 0
    print(tables.ceilings_table(run))
    print()
    print(tables.timers_table(run))
    print()
    print(tables.cells_table(run, include_ceilings))
    print()
    for block in (*tables.declared_pivot_tables(run), *tables.contrast_tables(run), *tables.accuracy_tables(run),
                  *filter(None, [tables.telemetry_table(run)])):
        print(block)
        print()
    print(tables.summary_line(run))
    return 0


class ProgressBar:
    """On a terminal, a live rich progress bar: cells done of the total, elapsed and remaining
    time, and the cell being measured. Elsewhere (CI logs, pipes) one line per cell."""

    def __init__(self, stream, enabled: bool = True):
        self.stream, self.enabled = stream, enabled
        self.tty = enabled and stream.isatty()
        self._progress = self._task = None

    def _start(self, total: int) -> None:
        from rich.console import Console
        from rich.progress import (
            BarColumn,
            MofNCompleteColumn,
            Progress,
            TextColumn,
            TimeElapsedColumn,
            TimeRemainingColumn,
        )

        self._progress = Progress(BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(), TextColumn("eta"),
                                  TimeRemainingColumn(), TextColumn("{task.description}"),
                                  console=Console(file=self.stream), transient=False)
        self._progress.start()
        self._task = self._progress.add_task("", total=total)

    def update(self, progress: runner.Progress) -> None:
        if not self.enabled:
            return
        status = progress.record.get("status", "?")
        if not self.tty:
            self.stream.write(f"[{progress.done}/{progress.total}] {status:9s} {progress.cell.key()}\n")
            self.stream.flush()
            return
        if self._progress is None:
            self._start(progress.total)
        self._progress.update(self._task, completed=progress.done, total=progress.total,
                              description=f"{status}: {progress.cell.key()}")

    def close(self) -> None:
        if self._progress is not None:
            self._progress.stop()
            self._progress = None
