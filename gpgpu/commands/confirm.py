"""`gpgpu compare --confirm`: measure the cells a comparison flagged again before believing it.

On a shared machine a whole cell can run 2-5x slower in one run because another job took the
cores. Measuring again *now* tells the machine from the code: each run's code is rebuilt where it
can be (this checkout when its code fingerprint matches the run's; else a git worktree at the
run's commit with its stored uncommitted patch, kept only when the rebuilt fingerprint matches) and
the suspect cells are measured in rounds, A's code and B's code taking turns (ABBA order, so a
machine that speeds up or slows down through the rounds favours neither side). Suspects are the
cells called slower or faster, and those whose difference was significant and beyond the threshold
but inside a noise floor a disturbed run raised (where a real slowdown hides on a noisy machine).
Each round is one observation per side, its fastest sample (interference only adds time; a whole
process can run slow, so samples within one are not independent): a verdict stands only when every
round of one side is beyond every round of the other and the median rounds differ beyond the
threshold, the way the first comparison pointed. Where only one side's code is at hand, that
side is measured again and judged against the other side's stored samples; where neither is, the
verdict stands, marked unconfirmed.

Where both runs' code is one gpgpu package (their kernels trees may differ), the rounds are paired
instead (commands/paired.py): one process builds both sides of each cell and times them in turns,
so a process's slow or fast state no longer decides the verdict. Every cell whose medians differ
beyond the threshold is then a suspect, and so is every cell whose first look was blind to a change
of the threshold's size (its noise floor above it); the first two paired rounds screen them.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import subprocess
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

from gpgpu.harness import provenance, results
from gpgpu.readout import compare

FLAGGED = ("slower", "faster")
DEFAULT_ROUNDS = 5  # complete separation of 5 rounds a side happens by chance 1 in 252 one way
ROUND_TIMEOUT_S = 900


@dataclass
class Code:
    """Where a run's code can be run again: a folder holding gpgpu/ (and kernels/), or None."""

    side: str
    root: Path | None
    how: str  # "this checkout", "commit 1a2b3c4 + patch (worktree)", or why it is not at hand
    kernel_dir: str | None = None


def locate_code(run: dict[str, Any], side: str, scratch: Path) -> Code:
    """The run's code: this checkout if the fingerprints match, else rebuilt from git."""
    prov = run.get("provenance") or {}
    stored = (prov.get("code") or {}).get("fingerprint")
    if not stored:
        return Code(side, None, "the run stores no code fingerprint (made before gpgpu kept one)")
    kernel_dir = _kernel_dir(prov)
    here = provenance.PACKAGE
    if provenance.code_fingerprint(here, Path(kernel_dir) if kernel_dir else None) == stored:
        return Code(side, here.parent, "this checkout", kernel_dir)
    return _rebuild(prov, side, stored, scratch)


def _kernel_dir(prov: dict[str, Any]) -> str | None:
    """The run's explicit --kernel-dir (tests' planted kernels), when it still exists."""
    path = (prov.get("code") or {}).get("kernel_dir")
    return path if path and Path(path).is_dir() else None


def _rebuild(prov: dict[str, Any], side: str, stored: str, scratch: Path) -> Code:
    commit = prov.get("commit") or {}
    if not commit.get("id"):
        return Code(side, None, "its code differs from this checkout and the run names no git commit")
    if commit.get("dirty") and "patch" not in commit:
        return Code(side, None, f"commit {commit['id'][:7]} had uncommitted changes too large to store")
    repo = provenance.PACKAGE.parent
    tree = scratch / f"code-{side}"
    made = subprocess.run(["git", "worktree", "add", "--detach", str(tree), commit["id"]], cwd=repo,
                          capture_output=True, text=True, check=False)
    if made.returncode:
        return Code(side, None, f"commit {commit['id'][:7]} cannot be checked out: {made.stderr.strip()[:120]}")
    if commit.get("patch"):
        applied = subprocess.run(["git", "apply", "--binary", "-"], cwd=tree, input=commit["patch"],
                                 capture_output=True, text=True, check=False)
        if applied.returncode:
            return Code(side, None, f"its stored patch does not apply to {commit['id'][:7]}")
    kernel_dir = _kernel_dir(prov)
    rebuilt = provenance.code_fingerprint(tree / "gpgpu", Path(kernel_dir) if kernel_dir else tree / "kernels")
    if rebuilt != stored:
        return Code(side, None, f"commit {commit['id'][:7]}{' + patch' if commit.get('patch') else ''} "
                    "does not rebuild its code (untracked files?)")
    return Code(side, tree, f"commit {commit['id'][:7]}{' + patch' if commit.get('patch') else ''} (worktree)",
                kernel_dir)


def remove_worktrees(codes: list[Code]) -> None:
    repo = provenance.PACKAGE.parent
    for code in codes:
        if code.root is not None and code.how.endswith("(worktree)"):
            subprocess.run(["git", "worktree", "remove", "--force", str(code.root)], cwd=repo,
                           capture_output=True, check=False)


# ---- measuring -----------------------------------------------------------------------------------

def matrix_toml(cells: list[dict[str, Any]], measure: dict[str, Any]) -> str:
    """A matrix of exactly these cells: one sweep per cell, every axis a single value."""
    lines = ["[measure]", *(f"{k} = {_toml(v)}" for k, v in measure.items()), ""]
    for c in cells:
        lines += [f"[[{c['workload']}]]", f"variants = [{_toml(c['variant'])}]",
                  f"backends = [{_toml(c['device'].split(':')[0])}]",
                  *(f"{k} = [{_toml(v)}]" for k, v in c["params"].items()), ""]
    return "\n".join(lines)


def _toml(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, float)):
        return repr(value)
    return json.dumps(str(value))  # a TOML basic string is a JSON string


Measurer = Callable[[Code, list[dict[str, Any]], int, Path], dict[str, list[float]]]


def measure_in(code: Code, cells: list[dict[str, Any]], seed: int, scratch: Path,
               measure: dict[str, Any] | None = None) -> dict[str, list[float]]:
    """Run `gpgpu run` from the code's folder on exactly these cells; their samples by key."""
    scratch.mkdir(parents=True, exist_ok=True)
    matrix = scratch / "cells.toml"
    matrix.write_text(matrix_toml(cells, measure or {}))
    db = scratch / "remeasure.sqlite"
    db.unlink(missing_ok=True)
    command = [sys.executable, "-m", "gpgpu", "run", "--matrix", str(matrix), "--db", str(db), "--no-ceilings",
               "--seed", str(seed), *(a for slug in sorted({c["device"] for c in cells}) for a in ("--device", slug))]
    if code.kernel_dir:
        command += ["--kernel-dir", code.kernel_dir]
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(code.root), os.environ.get("PYTHONPATH", "")])}
    done = subprocess.run(command, cwd=code.root, env=env, capture_output=True, text=True, timeout=ROUND_TIMEOUT_S,
                          check=False)
    if not db.exists():
        raise RuntimeError(f"re-measuring with {code.how} failed: {(done.stderr or done.stdout).strip()[-200:]}")
    run = results.load(results.parse_run_ref("latest", str(db)))
    return {c["key"]: list(c.get("samples") or []) for c in run["cells"] if c["status"] == "verified"}


# ---- judging ---------------------------------------------------------------------------------------

def suspects(rows: list[compare.Row], threshold: float, paired: bool = False) -> list[compare.Row]:
    """The rows worth measuring again: those called slower or faster, and those whose difference
    was significant and beyond the threshold but inside a noise floor that a disturbed run raised
    (a real slowdown on a noisy machine hides there). `paired`: also every row whose medians differ
    beyond the threshold, significant or not, and every row whose noise floor was above the
    threshold. Paired rounds tell a change from the machine, so they are worth spending where one
    run's noise hid the test (on llvmpipe a 1.3 x planted slowdown read p = 0.11 under a 413 % noise
    floor in one pair of runs, and B/A 0.81 under 140 % in another), and every row left unknown for
    too few samples on a side (a slow cell that one run's budget sampled 3-4 times: on PoCL here a
    40 ms reduce was never judged otherwise), since each paired round samples both sides itself."""
    out = []
    for r in rows:
        d = r.decision
        significant = d is not None and d.p_value is not None and d.p_value < compare.ALPHA
        masked = (r.verdict == "same" and d is not None and d.ratio is not None and (paired or significant)
                  and _outside(d.ratio, threshold))
        # paired: also a cell whose first look was blind to a change of the threshold's size (its noise
        # floor above the threshold), whichever way its medians fell
        blind = paired and r.verdict == "same" and d is not None and d.floor is not None and d.floor > threshold
        undersampled = paired and r.verdict == "unknown" and d is not None and d.reason.startswith(compare.TOO_FEW)
        if r.verdict in FLAGGED or masked or blind or undersampled:
            out.append(r)
    return out


def confirm(rows: list[compare.Row], run_a: dict[str, Any], run_b: dict[str, Any], threshold: float,
            rounds: int = DEFAULT_ROUNDS, measurer: Measurer | None = None,
            on_progress: Callable[[str], None] | None = None) -> list[compare.Row]:
    """The rows, with each suspect one re-judged from fresh samples (module docstring)."""
    if not suspects(rows, threshold, paired=True):
        return rows
    say = on_progress or (lambda text: None)
    scratch = Path(tempfile.mkdtemp(prefix="gpgpu-confirm-"))
    codes = [locate_code(run_a, "A", scratch), locate_code(run_b, "B", scratch)]
    try:
        for code in codes:
            say(f"{code.side}'s code: {code.how}")
        paired = measurer is None and paired_codes(codes)
        flagged = suspects(rows, threshold, paired)
        if not flagged:
            return rows
        cells_b = {c["key"]: c for c in run_b["cells"]}
        cells = [cells_b[r.key] for r in flagged]
        if paired:
            pairs = _measure_paired_rounds(codes, cells, run_b.get("seed") or 0, rounds, threshold, scratch, say)
            for row in flagged:
                _judge_paired(row, pairs.get(row.key) or [{"error": "not measured"}], threshold)
            return rows
        settings = (run_b.get("matrix") or {}).get("measure")
        measurer = measurer or (lambda code, cs, seed, where: measure_in(code, cs, seed, where, settings))
        fresh = _measure_rounds(codes, cells, run_b.get("seed") or 0, rounds, scratch, measurer, say)
        cells_a = {c["key"]: c for c in run_a["cells"]}
        for row in flagged:
            _rejudge(row, codes, fresh, cells_a[row.key], cells_b[row.key], threshold)
    finally:
        remove_worktrees(codes)
        shutil.rmtree(scratch, ignore_errors=True)
    return rows


def _measure_rounds(codes: list[Code], cells, seed: int, rounds: int, scratch: Path, measurer: Measurer,
                    say) -> dict[str, list[dict[str, list[float]]]]:
    """Per side, one {key: samples} per round; sides in ABBA order so neither always goes first."""
    at_hand = [c for c in codes if c.root is not None]
    fresh: dict[str, list[dict[str, list[float]]]] = {c.side: [] for c in at_hand}
    for i in range(rounds):
        for code in (at_hand if i % 2 == 0 else at_hand[::-1]):
            say(f"round {i + 1}/{rounds}: {len(cells)} cells with {code.side}'s code")
            fresh[code.side].append(measurer(code, cells, seed, scratch / f"{code.side}{i}"))
    return fresh


def paired_codes(codes: list[Code]) -> bool:
    """Whether both runs' code is at hand as one gpgpu package (the kernels trees may differ): then
    one process can build both sides and time them in turns (commands/paired.py)."""
    a, b = codes
    return a.root is not None and b.root is not None and a.root == b.root


def measure_paired(root: Path, cells: list[dict[str, Any]], kernel_dirs: tuple[str | None, str | None], seed: int,
                   scratch: Path) -> dict[str, Any]:
    """One process of commands/paired.py from `root`: both sides of each cell, in turns."""
    scratch.mkdir(parents=True, exist_ok=True)
    spec, out = scratch / "paired.json", scratch / "paired-out.json"
    spec.write_text(json.dumps({"cells": cells, "kernel_dirs": list(kernel_dirs), "seed": seed}))
    out.unlink(missing_ok=True)
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(root), os.environ.get("PYTHONPATH", "")])}
    done = subprocess.run([sys.executable, "-m", "gpgpu.commands.paired", str(spec), str(out)], cwd=root, env=env,
                          capture_output=True, text=True, timeout=ROUND_TIMEOUT_S, check=False)
    if not out.exists():
        raise RuntimeError(f"paired re-measuring failed: {(done.stderr or done.stdout).strip()[-200:]}")
    return json.loads(out.read_text())


def _measure_paired_rounds(codes: list[Code], cells, seed: int, rounds: int, threshold: float, scratch: Path,
                           say) -> dict[str, list[dict[str, Any]]]:
    """{cell key: its paired rounds}. The first two rounds screen: a cell whose ratio is within half
    the threshold in both gets no more rounds (its verdict is "same" from them), so a noisy run's
    many blind cells cost two rounds each. Two, because on llvmpipe about one process in eight ran a
    1.3 x planted slowdown at B/A 0.95-0.97, as if the change were not there."""
    kernel_dirs = (codes[0].kernel_dir, codes[1].kernel_dir)
    found: dict[str, list[dict[str, Any]]] = {c["key"]: [] for c in cells}
    for i in range(rounds):
        say(f"round {i + 1}/{rounds}: {len(cells)} cells, A's and B's kernels in turns in one process")
        for key, pair in measure_paired(codes[0].root, cells, kernel_dirs, seed, scratch / f"paired{i}").items():
            found[key].append(pair)
        if i == 1:
            cells = [c for c in cells if any(_beyond_half(pair, threshold) for pair in found[c["key"]])]
            if not cells:
                break
    return found


def _beyond_half(pair: dict[str, Any], threshold: float) -> bool:
    return "error" not in pair and _outside(_turn_ratio(pair), threshold / 2)


def _outside(ratio: float, threshold: float) -> bool:
    """Whether a ratio B/A is slower or faster by more than the threshold."""
    return ratio > 1 + threshold or ratio < 1 / (1 + threshold)


def _turn_ratio(pair: dict[str, Any]) -> float:
    """One paired round's B/A: the median over its turns of B's fastest sample over A's in the same
    turn (the two halves of a turn see the same stretch of the machine's time). On llvmpipe at 2^20,
    6 processes of the same code read 0.95-1.01 this way, where each side's fastest sample over all
    turns read 0.93-1.05 (a rare fast sample decides a minimum); 4 of a 1.3 x plant 1.32-1.42."""
    return _median([b / a for a, b in zip(pair["A"], pair["B"])])


def _judge_paired(row: compare.Row, pairs: list[dict[str, Any]], threshold: float) -> None:
    """The verdict from paired rounds: each process timed A and B in turns, so its ratio B/A
    (_turn_ratio) is one observation free of the process's own state. A verdict stands when the
    median ratio is beyond the threshold and the rounds agree on the side of 1: all of them, or all
    but one from 5 rounds on (on llvmpipe one process in five can hide a real 1.3 x: rounds
    1.43/1.64/0.98/1.61/1.49; the same code's rounds stay within about 0.95-1.01, so the threshold
    on the median is what keeps it "same"). The paired rounds set the direction, not the first
    look: on llvmpipe a run of a 1.3 x planted slowdown first read B/A 0.81, then 1.20-1.47."""
    errors = [p["error"] for p in pairs if "error" in p]
    if errors:
        return _unconfirmed(row, f"a paired round did not measure: {errors[0]}")
    ratios = [_turn_ratio(p) for p in pairs]
    ratio = _median(ratios)
    direction = "slower" if ratio > 1 else "faster"
    against = sum(1 for r in ratios if (r <= 1 if direction == "slower" else r >= 1))
    agree = against <= (1 if len(ratios) >= 5 else 0)
    beyond = ratio > 1 + threshold if direction == "slower" else ratio < 1 / (1 + threshold)
    confirmed = agree and beyond
    detail = (f"{len(ratios)} rounds, A's and B's kernels in turns in each process: B/A {ratio:.3f} (median round); "
              f"per round {'/'.join(f'{r:.3f}' for r in ratios)}, {against} against; "
              f"{'apart' if confirmed else 'overlapping or within'}")
    _settle(row, direction, confirmed, ratio, detail, [min(p["A"]) for p in pairs], [min(p["B"]) for p in pairs],
            paired_ratios=ratios)


def _settle(row: compare.Row, direction: str, confirmed: bool, ratio: float, detail: str, best_a: list[float],
            best_b: list[float], **extra) -> None:
    """Write the re-judged verdict into the row, keeping the first comparison's beside it."""
    first = row.decision
    was = f"first {row.verdict}" + (f" B/A {first.ratio:.3f}, floor {first.floor:.0%}"
                                     if first and first.ratio and first.floor is not None else "")
    row.extra.update(first={"verdict": row.verdict, **(first.__dict__ if first else {})}, confirmed=confirmed,
                     fastest_a=best_a, fastest_b=best_b, ratio=ratio, **extra)
    row.median_a, row.median_b = _median(best_a), _median(best_b)
    row.decision = compare.Decision(direction if confirmed else "same", detail, ratio=ratio)
    row.verdict = direction if confirmed else "same"
    row.reason = f"{'confirmed' if confirmed else 'not reproduced'} ({was}): {detail}"


def _rejudge(row: compare.Row, codes: list[Code], fresh, cell_a, cell_b, threshold: float) -> None:
    rounds_a = [r.get(row.key, []) for r in fresh.get("A", [])]
    rounds_b = [r.get(row.key, []) for r in fresh.get("B", [])]
    if not rounds_a and not rounds_b:
        why = "; ".join(f"{c.side}: {c.how}" for c in codes)
        return _unconfirmed(row, f"neither run's code is at hand ({why})")
    # a side not at hand is represented by its stored samples, once per round
    pool_a = rounds_a or [list(cell_a.get("samples") or [])] * len(rounds_b)
    pool_b = rounds_b or [list(cell_b.get("samples") or [])] * len(rounds_a)
    if any(not s for s in pool_a + pool_b):
        return _unconfirmed(row, "a re-measured round did not verify")
    how = ("A and B interleaved" if rounds_a and rounds_b
           else f"{'A' if rounds_a else 'B'} again against {'B' if rounds_a else 'A'}'s stored samples")
    _judge_fresh(row, pool_a, pool_b, how, threshold)


def _unconfirmed(row: compare.Row, why: str) -> None:
    row.reason = f"{row.reason}; not confirmed: {why}"
    row.extra["confirmed"] = None


def _judge_fresh(row: compare.Row, pool_a: list[list[float]], pool_b: list[list[float]], how: str,
                 threshold: float) -> None:
    """The verdict from the fresh rounds, each round (one process) one observation per side: its
    fastest sample, since interference only ever adds time. A process on a shared machine can land
    in a slow state for its whole life (cores, caches, a GL driver's threads), so samples within
    one process are not independent evidence and rounds are. A verdict stands when every round of
    one side is beyond every round of the other (a permutation test: by chance 1 / C(2k, k) one
    way for k rounds a side) and the median rounds differ beyond the threshold, the way the first
    comparison pointed."""
    first = row.decision
    best_a, best_b = [min(r) for r in pool_a], [min(r) for r in pool_b]
    ratio = _median(best_b) / _median(best_a)
    direction = "slower" if (first.ratio if first and first.ratio else ratio) > 1 else "faster"
    if direction == "slower":
        confirmed = min(best_b) > max(best_a) and ratio > 1 + threshold
    else:
        confirmed = max(best_b) < min(best_a) and ratio < 1 / (1 + threshold)
    chance = 1 / math.comb(len(best_a) + len(best_b), len(best_a))
    detail = (f"{len(pool_b)} rounds, {how}: B/A {ratio:.3f} (median round's fastest sample); fastest per round "
              f"A {_ms_list(best_a)} ms, B {_ms_list(best_b)} ms; {'apart' if confirmed else 'overlapping or within'} "
              f"(by chance {chance:.2g})")
    _settle(row, direction, confirmed, ratio, detail, best_a, best_b)


def _ms_list(values: list[float]) -> str:
    return "/".join(f"{v * 1e3:.4g}" for v in values)


def _median(samples: list[float]) -> float:
    ordered = sorted(samples)
    mid = len(ordered) // 2
    return ordered[mid] if len(ordered) % 2 else (ordered[mid - 1] + ordered[mid]) / 2
