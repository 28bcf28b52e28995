"""`gpgpu interop`: the hand-offs between the APIs (the `interop` workload) measured as cells of
the harness, in the same database and report as any run, then two tables of their own: each
zero-copy path (DLPack, wp.RegisteredGLBuffer, cl_khr_gl_sharing) beside its staged twin at the
same size and direction, and the particle pipeline's per-frame stages (the step, the hand-off,
the draw + read-back, the whole frame) per strategy.

Without --matrix it measures DEFAULT_SWEEPS: every path at 2^20 floats both ways, the images at
2^18 pixels, the pipeline at 2^16 particles."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, TextIO

from gpgpu.harness import matrix as matrix_mod
from gpgpu.harness import results, runner
from gpgpu.readout import tables
from gpgpu.readout.tables import render
from gpgpu.workloads.axes import parse_set_option

WORKLOAD = "interop"
STAGED = "staged"
MEASURE = {"budget_s": 0.3, "min_samples": 5, "noise_target": 0.02, "warmup": 2}
DEFAULT_SWEEPS = [
    {"variants": ["gl-warp-registered", "gl-warp-staged", "gl-cl-sharing", "gl-cl-staged", "warp-jax-dlpack",
                  "warp-jax-staged", "warp-numpy-dlpack", "warp-numpy-staged", "warp-cupy-dlpack",
                  "warp-cupy-staged"], "n": ["2^20"], "direction": ["forward", "both"]},
    {"variants": ["image-gl-texture", "image-cl-image", "image-warp"], "n": ["2^18"], "pixel": ["rgba8", "rgba32f"]},
    {"variants": ["particles-gl-vbo"], "backends": ["opencl"], "n": ["2^16"], "strategy": ["staged", "sharing"],
     "stage": ["step", "handoff", "render", "frame"]},
    {"variants": ["particles-gl-vbo"], "backends": ["warp"], "n": ["2^16"], "strategy": ["staged", "registered"],
     "stage": ["step", "handoff", "render", "frame"]},
]


def default_matrix() -> matrix_mod.Matrix:
    return matrix_mod.Matrix(source="gpgpu interop (built-in sweeps)", measure=dict(MEASURE),
                             sweeps={WORKLOAD: [dict(s) for s in DEFAULT_SWEEPS]})


def twin_of(variant: str) -> str | None:
    """The staged twin of a zero-copy path (gl-warp-registered -> gl-warp-staged); None for a staged one."""
    head, _, mode = variant.rpartition("-")
    return None if mode == STAGED or not head else f"{head}-{STAGED}"


def _ms(seconds: float | None) -> str:
    return "-" if seconds is None else f"{seconds * 1e3:.4g}"


def handoff_rows(cells: list[dict[str, Any]]) -> list[list[Any]]:
    """One row per verified zero-copy cell whose staged twin verified at the same state."""
    verified = {(c["device"], c["variant"], tuple(sorted(c["params"].items()))): c for c in cells
                if c["workload"] == WORKLOAD and c["status"] == "verified"}
    rows = []
    for (device, variant, state), cell in verified.items():
        twin = twin_of(variant)
        other = verified.get((device, twin, state)) if twin else None
        if other is None or "pixel" in dict(state) or "stage" in dict(state):
            continue
        ratio = cell["median_s"] / other["median_s"] if other["median_s"] else None
        rows.append([device, variant, " ".join(f"{k}={v}" for k, v in state), _ms(cell["median_s"]),
                     _ms(other["median_s"]), "-" if ratio is None else f"{ratio:.3g}"])
    return sorted(rows)


def pipeline_rows(cells: list[dict[str, Any]]) -> list[list[Any]]:
    """Per device, n and strategy: the median of each stage, and the hand-off over the step."""
    found: dict[tuple, dict[str, float]] = {}
    for c in cells:
        p = c["params"]
        if c["workload"] == WORKLOAD and c["status"] == "verified" and "stage" in p:
            found.setdefault((c["device"], p["n"], p["strategy"], p["frame"]), {})[p["stage"]] = c["median_s"]
    rows = []
    for (device, n, strategy, side), stages in sorted(found.items()):
        step, handoff = stages.get("step"), stages.get("handoff")
        ratio = f"{handoff / step:.3g}" if step and handoff else "-"
        rows.append([device, n, strategy, side, *(_ms(stages.get(s)) for s in ("step", "handoff", "render", "frame")),
                     ratio])
    return rows


def summary(run: dict[str, Any]) -> str:
    cells = run["cells"]
    blocks = [render(["device", "path", "state", "ms", "staged twin ms", "path / twin"], handoff_rows(cells)),
              render(["device", "particles", "strategy", "frame px", "step ms", "hand-off ms", "render ms",
                      "frame ms", "hand-off / step"], pipeline_rows(cells))]
    skipped = sorted({f"{c['variant']} on {c['device']}: {c['reason']}" for c in cells
                      if c["workload"] == WORKLOAD and c["status"] == "skipped"})
    if skipped:
        blocks.append("not offered here:\n" + "\n".join(f"  {line}" for line in skipped))
    return "\n\n".join(blocks)


def main(args, argv: list[str], out: TextIO,
         on_progress: Callable[[runner.Progress], None] | None = None) -> int:
    """Measure the interop matrix; 0 when every cell verified or was skipped with a reason."""
    matrix = matrix_mod.load(args.matrix) if args.matrix else default_matrix()
    selection = matrix_mod.Selection(workloads=[WORKLOAD], variants=args.variant, backends=args.backend,
                                     devices=args.device, overrides=dict(parse_set_option(s) for s in args.set))
    measure = dict(matrix.measure)
    if args.budget is not None:
        measure["budget_s"] = matrix_mod.check_measure_value("--budget", "budget_s", args.budget)
    timeout = measure.pop("timeout_s", 120.0) if args.timeout is None else args.timeout
    measure.pop("timeout_s", None)
    db = args.db or str(results.DEFAULT_DB)
    options = runner.RunOptions(database=db, seed=1234 if args.seed is None else args.seed, measure=measure,
                                timeout_s=timeout, ceilings=False)
    run_id = runner.run(matrix, selection, options, argv, on_progress)
    run = results.load(results.RunRef(results.Path(db), run_id))
    out.write(tables.cells_table(run) + "\n\n" + summary(run) + "\n\n" + tables.summary_line(run) + "\n")
    return 0 if all(c["status"] in ("verified", "skipped") for c in run["cells"]) else 1
