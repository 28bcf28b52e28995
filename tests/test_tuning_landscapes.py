"""benchmarks/tuning/compare_kernel_tuner.py's judge of "within 5 % of the optimum": by a settled
landscape's ratios where results/settled.json settled that very run, else by recorded medians."""

from __future__ import annotations

import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks" / "tuning"))

import compare_kernel_tuner as ckt  # noqa: E402 - after the sys.path line
from gpgpu.harness.tune.space import point_key  # noqa: E402 - after the sys.path line


def landscape(run_id: int = 7) -> ckt.Landscape:
    medians = {"8x8": 2.6e-3, "32x8": 1.5e-3, "16x8": 2.0e-3}  # 32x8 recorded fastest, in a quiet second
    points = {point_key({"group": g}): {"median_s": m, "params": {"group": g}} for g, m in medians.items()}
    return ckt.Landscape(ckt.STUDIES[0], {"id": run_id}, None, points, sweep_s=1.0)


def settled_file(tmp_path: Path, run_id: int) -> Path:
    points = [{"point": {"group": "8x8"}, "ratio": 1.0, "verdict": "fastest", "median_s": 2.6e-3, "reason": ""},
              {"point": {"group": "32x8"}, "ratio": 1.067, "verdict": "slower", "median_s": 1.5e-3, "reason": ""},
              {"point": {"group": "16x8"}, "ratio": 1.02, "verdict": "same", "median_s": 2.0e-3, "reason": ""}]
    path = tmp_path / "settled.json"
    path.write_text(json.dumps({"blur/separable-local": {"run": run_id, "points": points}}))
    return path


def test_recorded_medians_judge_where_the_run_is_not_settled(tmp_path):
    land = ckt.load_settled(settled_file(tmp_path, run_id=3), landscape(run_id=7))  # another run's ratios
    assert land.settled is None
    assert [land.reached(point_key({"group": g}), 0.05) for g in ("32x8", "8x8", "16x8")] == [True, False, False]


def test_settled_ratios_judge_where_that_run_is_settled(tmp_path):
    land = ckt.load_settled(settled_file(tmp_path, run_id=7), landscape(run_id=7))
    assert [land.reached(point_key({"group": g}), 0.05) for g in ("32x8", "8x8", "16x8")] == [False, True, True]
    assert land.near(0.05) == 2


def test_a_missing_settled_file_leaves_the_landscape_as_recorded(tmp_path):
    assert ckt.load_settled(tmp_path / "none.json", landscape()).settled is None
