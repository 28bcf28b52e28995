"""`gpgpu compare A B`: noise-aware comparison of two runs, cell by cell.

Cells are matched by identity: the same cell key, the same device fingerprint (device, driver,
size, host) and the same timer. Cells timed differently or on another device are *incomparable*,
never compared. Two verified cells get a verdict from their raw sample sets (`decide`):

- faster / slower: a Mann-Whitney U test (p < ALPHA) and a seeded bootstrap confidence interval
  of the ratio of medians (excluding 1) agree, the ratio of medians is beyond the noise floor
  max(threshold, NOISE_K x the larger of the two sides' relative noise), and the ratio of the
  fastest samples is beyond the threshold in the same direction (slower code slows its best case
  too; a machine busy with another job slows most samples but rarely all of them). A side's noise
  is the largest of: its stored IQR/median, its samples' IQR/median and half their 10-90% range
  over the median, its drift (the median of its last third of samples against its first third),
  and its device's noise in that run (the median noise of the device's cells: a short cell can
  catch a disturbed machine in one state and look quiet). Drift between two runs on a shared
  machine is larger than the spread within one, so the floor is a multiple of the spread, and
  it is at least the pair's drift: per device, how far the cells' ratios of medians scatter
  around their common ratio (DRIFT_K robust standard deviations of the log ratios over every
  cell both runs verified). A machine that was busier for part of one run scatters the ratios;
  a change that slows every cell alike shifts them without scattering them, and is still caught.
- same: otherwise.
- unknown: too few samples on a side (fewer than MIN_SAMPLES), or a side skipped.

Beyond those: `failed` (not failed in A, failed / crashed / timed out in B: a regression),
`fixed` (failed in A, verified in B), `skipped` (skipped in both), `only in A` / `only in B`.
"""

from __future__ import annotations

import math
import re
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from gpgpu.errors import GpgpuError
from gpgpu.readout import specs
from gpgpu.readout.tables import render

ALPHA = 0.05
NOISE_K = 3.0
DRIFT_K = 3.0
DRIFT_MIN_CELLS = 8  # fewer matched cells on a device: no drift estimate
MIN_SAMPLES = 5
TOO_FEW = "too few samples"  # an unknown whose sides both verified: a slow cell, not a skip
RESAMPLES = 1000
DEFAULT_THRESHOLD = 0.05
FAILED = ("failed", "timeout", "crashed")
VERDICTS = ("slower", "failed", "faster", "fixed", "same", "unknown", "incomparable", "skipped",
            "only in A", "only in B")
FAIL_ON_FORM = "slower:N% (for example slower:5%)"


@dataclass(frozen=True)
class Decision:
    """The verdict on two sample sets. `ratio` is median(B) / median(A): above 1 is slower.
    `floor` is the relative effect a change had to exceed; `ci` the bootstrap 95% interval of
    the ratio; `p_value` the two-sided Mann-Whitney U p-value."""

    verdict: str
    reason: str
    ratio: float | None = None
    ci: tuple[float, float] | None = None
    p_value: float | None = None
    floor: float | None = None
    noise_a: float | None = None
    noise_b: float | None = None


def relative_noise(samples: np.ndarray, stored: float | None = None) -> float:
    """The larger of the stored IQR/median, the samples' IQR/median and their drift."""
    x = np.asarray(samples, dtype=np.float64)
    median = float(np.median(x))
    if median <= 0:
        return math.inf
    q10, q25, q75, q90 = np.percentile(x, [10, 25, 75, 90])
    # the IQR, and half the 10-90% range: a second mode (a core taken by another job for part
    # of the cell) that holds fewer than a quarter of the samples shows only in the tails
    noise = max(float(q75 - q25), float(q90 - q10) / 2) / median
    if x.size >= 9:
        third = x.size // 3
        drift = abs(float(np.median(x[-third:])) - float(np.median(x[:third]))) / median
        noise = max(noise, drift)
    if stored is not None and math.isfinite(stored):
        noise = max(noise, float(stored))
    return noise


def mann_whitney_p(a: np.ndarray, b: np.ndarray) -> float:
    """Two-sided p-value of the Mann-Whitney U test (scipy.stats: the normal approximation with
    tie and continuity corrections, which is what sample sets of timings with ties need)."""
    from scipy.stats import mannwhitneyu

    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    if np.ptp(np.concatenate([a, b])) == 0:
        return 1.0  # every sample equal: nothing to rank
    return float(mannwhitneyu(a, b, alternative="two-sided", method="asymptotic", use_continuity=True).pvalue)


def bootstrap_ratio_ci(a: np.ndarray, b: np.ndarray, resamples: int = RESAMPLES,
                       seed: int = 0) -> tuple[float, float]:
    """95% percentile interval of median(B) / median(A) over seeded resamples of both sets
    (scipy.stats.bootstrap, unpaired; the percentile method, since BCa's jackknife is costly and
    unstable for medians of a few dozen samples)."""
    from scipy.stats import bootstrap

    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)

    def ratio(x, y, axis=-1):
        return np.median(y, axis=axis) / np.median(x, axis=axis)

    result = bootstrap((a, b), ratio, n_resamples=resamples, paired=False, vectorized=True,
                       confidence_level=0.95, method="percentile", rng=np.random.default_rng(seed))
    return float(result.confidence_interval.low), float(result.confidence_interval.high)


def decide(a, b, noise_a: float | None = None, noise_b: float | None = None,
           threshold: float = DEFAULT_THRESHOLD, seed: int = 0, drift: float = 0.0) -> Decision:
    """faster / slower / same / unknown for B against A, from the raw samples (seconds), each
    run's stored relative noise and the pair's relative drift on the device (pair_drift).
    Pure: the same inputs give the same decision."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    if a.size < MIN_SAMPLES or b.size < MIN_SAMPLES:
        return Decision("unknown", f"{TOO_FEW} ({a.size} in A, {b.size} in B; need {MIN_SAMPLES})")
    if not (np.all(np.isfinite(a)) and np.all(np.isfinite(b))) or a.min() <= 0 or b.min() <= 0:
        return Decision("unknown", "samples that are not positive finite times")
    ratio = float(np.median(b) / np.median(a))
    na, nb = relative_noise(a, noise_a), relative_noise(b, noise_b)
    floor = max(threshold, NOISE_K * max(na, nb), drift)
    p = mann_whitney_p(a, b)
    ci = bootstrap_ratio_ci(a, b, seed=seed)
    common = {"ratio": ratio, "ci": ci, "p_value": p, "floor": floor, "noise_a": na, "noise_b": nb}
    effect = f"B/A {ratio:.3f}, 95% CI [{ci[0]:.3f}, {ci[1]:.3f}], p={p:.2g}"
    significant = p < ALPHA and (ci[0] > 1 or ci[1] < 1)
    if not significant:
        return Decision("same", f"{effect}: not significant", **common)
    best = float(b.min() / a.min())
    if ratio > 1 + floor and ci[0] > 1:
        if best <= 1 + threshold:
            return Decision("same", f"{effect}: but B's fastest sample is as fast as A's (B/A {best:.3f}): "
                            "interference, not slower code", **common)
        return Decision("slower", f"{effect}: beyond the noise floor {floor:.0%}", **common)
    if ratio < 1 / (1 + floor) and ci[1] < 1:
        if best >= 1 / (1 + threshold):
            return Decision("same", f"{effect}: but A's fastest sample is as fast as B's (B/A {best:.3f}): "
                            "interference, not faster code", **common)
        return Decision("faster", f"{effect}: beyond the noise floor {floor:.0%}", **common)
    return Decision("same", f"{effect}: within the noise floor {floor:.0%} "
                    f"(noise A {na:.1%}, B {nb:.1%})", **common)


def parse_fail_on(text: str) -> float:
    """`slower:5%` -> 0.05."""
    match = re.fullmatch(r"\s*slower:(\d+(?:\.\d*)?|\.\d+)%\s*", text or "")
    if not match:
        raise GpgpuError(f"--fail-on must be {FAIL_ON_FORM}; got {text!r}")
    value = float(match.group(1)) / 100
    if not 0 < value < 10:
        raise GpgpuError(f"--fail-on threshold must be between 0% and 1000% ({FAIL_ON_FORM}); got {text!r}")
    return value


@dataclass
class Row:
    """One cell key of the comparison."""

    key: str
    verdict: str
    reason: str
    device: str = ""
    label: str = ""
    median_a: float | None = None
    median_b: float | None = None
    decision: Decision | None = None
    extra: dict[str, Any] = field(default_factory=dict)

    def as_dict(self) -> dict[str, Any]:
        data = asdict(self)
        data["decision"] = asdict(self.decision) if self.decision else None
        return data


def compare_runs(run_a: dict[str, Any], run_b: dict[str, Any],
                 threshold: float = DEFAULT_THRESHOLD) -> list[Row]:
    """Every cell of either run with its verdict, in A's order then B's new cells; each row
    under A's key where A has the cell."""
    cells_a = {identity(c): c for c in run_a["cells"]}
    cells_b = {identity(c): c for c in run_b["cells"]}
    noise = (device_noise(run_a), device_noise(run_b), pair_drift(cells_a, cells_b))
    rows = []
    for ident in [*cells_a, *(k for k in cells_b if k not in cells_a)]:
        a, b = cells_a.get(ident), cells_b.get(ident)
        rows.append(_compare_cell((a or b)["key"], a, b, run_a, run_b, threshold, noise))
    return rows


def identity(cell: dict[str, Any]) -> str:
    """What makes two stored cells the same cell across versions of the suite: the key without
    the `axis=value` pairs that hold today's default of their axis. An axis added after a run was
    stored (gemm's `storage`, reduce's `local_extra`) is missing from that run's keys, and its
    default is what those cells ran, so a baseline from before the axis still matches."""
    today = specs.current_summary(cell.get("workload") or "")
    prefix = f"{cell.get('workload')}/{cell.get('variant')} {cell.get('device')} "
    key = cell["key"]
    if today is None or not key.startswith(prefix):  # a workload this version lacks: the key as stored
        return key
    defaults = {name: str((axis.get("default") or [None])[0]) for name, axis in today["axes"].items()}
    pairs = (pair.partition("=") for pair in key[len(prefix):].split(" ") if pair)
    kept = [f"{name}={value}" for name, _, value in pairs if defaults.get(name) != value]
    return prefix + " ".join(kept)


def pair_drift(cells_a: dict[str, dict], cells_b: dict[str, dict]) -> dict[str, float]:
    """Per device, the relative effect that the scatter between the two runs alone explains:
    exp(DRIFT_K x robust sd of log(median B / median A)) - 1 over the cells both runs verified.
    The scatter is taken about the common ratio, so a uniform shift (every cell 1.5x slower)
    leaves it near zero and stays visible."""
    logs: dict[str, list[float]] = {}
    for key, a in cells_a.items():
        b = cells_b.get(key)
        if b is None or a["status"] != "verified" or b["status"] != "verified":
            continue
        if (a.get("median_s") or 0) > 0 and (b.get("median_s") or 0) > 0:
            logs.setdefault(a["device"], []).append(math.log(b["median_s"] / a["median_s"]))
    drift = {}
    for device, values in logs.items():
        if len(values) >= DRIFT_MIN_CELLS:
            x = np.asarray(values)
            sigma = 1.4826 * float(np.median(np.abs(x - np.median(x))))
            drift[device] = math.exp(DRIFT_K * sigma) - 1
    return drift


def device_noise(run: dict[str, Any]) -> dict[str, float]:
    """Per device, the median relative noise of the run's verified cells: how disturbed the
    machine was during this run. A short cell can catch the machine in one state (a core taken
    by another job) and look quiet, so no cell of the device counts as quieter than this."""
    per: dict[str, list[float]] = {}
    for c in run["cells"]:
        if c["status"] == "verified" and len(c.get("samples") or []) >= MIN_SAMPLES:
            per.setdefault(c["device"], []).append(relative_noise(np.asarray(c["samples"]), c.get("rel_noise")))
    return {slug: float(np.median(values)) for slug, values in per.items()}


def _fingerprint(run: dict[str, Any], slug: str) -> str | None:
    return (run.get("devices", {}).get(slug) or {}).get("fingerprint")


def _compare_cell(key, a, b, run_a, run_b, threshold, noise) -> Row:
    some = a or b
    row = Row(key, "", "", device=some["device"], label=_label(run_a if a is not None else run_b, some))
    if a is None or b is None:
        row.verdict = "only in A" if b is None else "only in B"
        row.reason = f"{some['status']} in {'A' if b is None else 'B'}"
        return row
    row.median_a, row.median_b = a.get("median_s"), b.get("median_s")
    fa, fb = _fingerprint(run_a, a["device"]), _fingerprint(run_b, b["device"])
    if fa is None or fb is None or fa != fb:
        row.verdict = "incomparable"
        row.reason = (f"device fingerprint differs (A {fa}, B {fb}): another device, driver or host"
                      if fa and fb else f"no device fingerprint stored in {'A' if fa is None else 'B'}")
        return row
    if (a.get("timer") or "") != (b.get("timer") or ""):
        row.verdict = "incomparable"
        row.reason = f"timed differently: A by {a.get('timer') or '(none)'}, B by {b.get('timer') or '(none)'}"
        return row
    sa, sb = a["status"], b["status"]
    if sb in FAILED and sa not in FAILED:
        row.verdict, row.reason = "failed", f"{sa} in A, {sb} in B: {b.get('reason', '')}"
    elif sa in FAILED and sb == "verified":
        row.verdict, row.reason = "fixed", f"{sa} in A, verified in B"
    elif sa in FAILED and sb in FAILED:
        row.verdict, row.reason = "unknown", f"{sa} in A and {sb} in B: {b.get('reason', '')}"
    elif sa == "skipped" and sb == "skipped":
        row.verdict, row.reason = "skipped", b.get("reason", "")
    elif sa != "verified" or sb != "verified":
        side, cell = ("A", a) if sa != "verified" else ("B", b)
        row.verdict, row.reason = "unknown", f"{cell['status']} in {side}: {cell.get('reason', '')}"
    else:
        noise_a = max(a.get("rel_noise") or 0.0, noise[0].get(a["device"], 0.0))
        noise_b = max(b.get("rel_noise") or 0.0, noise[1].get(b["device"], 0.0))
        decision = decide(a.get("samples") or [], b.get("samples") or [], noise_a, noise_b, threshold,
                          drift=noise[2].get(a["device"], 0.0))
        row.decision, row.verdict, row.reason = decision, decision.verdict, decision.reason
    return row


def _label(run: dict[str, Any], cell: dict[str, Any]) -> str:
    return f"{cell['workload']}/{cell['variant']} {specs.state(run, cell)}"


def counts(rows: list[Row]) -> dict[str, int]:
    out: dict[str, int] = {}
    for r in rows:
        out[r.verdict] = out.get(r.verdict, 0) + 1
    return {v: out[v] for v in VERDICTS if v in out}


def regressions(rows: list[Row]) -> list[Row]:
    """What --fail-on fails on: cells slower beyond the threshold and new failures."""
    return [r for r in rows if r.verdict in ("slower", "failed")]


def _ms(seconds: float | None) -> str:
    return "" if seconds is None else f"{seconds * 1e3:.4g}"


def table(rows: list[Row], show_all: bool = False) -> str:
    shown = [r for r in rows if show_all or r.verdict not in ("same", "skipped")]
    order = {v: i for i, v in enumerate(VERDICTS)}
    shown.sort(key=lambda r: order.get(r.verdict, len(order)))
    body = []
    for r in shown:
        d = r.decision
        body.append([r.verdict, r.device, r.label, _ms(r.median_a), _ms(r.median_b),
                     f"{d.ratio:.3f}" if d and d.ratio else "",
                     f"{d.floor:.0%}" if d and d.floor is not None else "", r.reason[:120]])
    return render(["verdict", "device", "cell", "A ms", "B ms", "B/A", "floor", "why"], body)


def summary_line(rows: list[Row], run_a: dict, run_b: dict, threshold: float) -> str:
    parts = ", ".join(f"{n} {v}" for v, n in counts(rows).items()) or "no cells"
    drift = pair_drift({c["key"]: c for c in run_a["cells"]}, {c["key"]: c for c in run_b["cells"]})
    drifts = ", ".join(f"{d} {v:.0%}" for d, v in sorted(drift.items()))
    return ((f"drift floor between the runs: {drifts}\n" if drifts else "")
            + f"compare run {run_a['id']} ({run_a['database']}) -> run {run_b['id']} ({run_b['database']}), "
            f"threshold {threshold:.0%}: {parts}")
