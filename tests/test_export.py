"""`gpgpu export`: a stored run as JSON (provenance and cells) or CSV (params flattened)."""

from __future__ import annotations

import csv
import io
import json
import subprocess
import sys
from pathlib import Path

import pytest

from gpgpu.harness.results import load, parse_run_ref

ROOT = Path(__file__).resolve().parent.parent
REFERENCE = ROOT / "reports" / "reference" / "cpu-2core" / "quick.sqlite"


def gpgpu(*args, timeout=120):
    return subprocess.run([sys.executable, "-m", "gpgpu", *args], cwd=ROOT, capture_output=True, check=False,
                          text=True, timeout=timeout)


def test_json_export_holds_provenance_and_every_cell(tmp_path):
    out = tmp_path / "run.json"
    result = gpgpu("export", f"{REFERENCE}#1", "--format", "json", "--out", str(out))
    assert result.returncode == 0, result.stderr
    data = json.loads(out.read_text())
    run = load(parse_run_ref(f"{REFERENCE}#1"))
    assert data["id"] == 1 and data["provenance"] == run["provenance"] and data["seed"] == run["seed"]
    assert set(data["devices"]) == set(run["devices"])
    assert [c["key"] for c in data["cells"]] == [c["key"] for c in run["cells"]]
    verified = next(c for c in data["cells"] if c["status"] == "verified" and c["workload"] == "reduce")
    assert verified["samples"] and verified["timer"] and "ceiling_fraction" in verified


def test_csv_export_flattens_params_one_row_per_cell():
    result = gpgpu("export", f"{REFERENCE}#1", "--format", "csv")
    assert result.returncode == 0, result.stderr
    rows = list(csv.DictReader(io.StringIO(result.stdout)))
    run = load(parse_run_ref(f"{REFERENCE}#1"))
    assert len(rows) == len(run["cells"])
    by_key = {r["key"]: r for r in rows}
    for cell in run["cells"]:
        row = by_key[cell["key"]]
        assert row["status"] == cell["status"] and row["timer"] == (cell["timer"] or "")
        for k, v in cell["params"].items():  # as the tables write it, the number beside where it differs
            assert row[f"param.{k}"] == str(v) or row[f"param.{k}.value"] == str(v), (k, v, row[f"param.{k}"])
        if "n" in cell["params"] and cell["params"]["n"] == 2**20:
            assert row["param.n"] == "2^20"
        if cell["median_s"] is not None:
            assert float(row["median_s"]) == pytest.approx(cell["median_s"])
            assert json.loads(row["samples"]) == pytest.approx(cell["samples"])
    blur = next(r for r in rows if r["workload"] == "blur")
    assert blur["param.n"] == "" and blur["param.radius"]


@pytest.mark.parametrize("args, message", [
    (["--format", "xml"], "unknown export format 'xml'; valid: json, csv"),
    (["--out", "/nonexistent-dir/x.json"], "cannot write /nonexistent-dir/x.json"),
])
def test_bad_export_input_is_one_line(args, message):
    result = gpgpu("export", f"{REFERENCE}#1", *args)
    assert result.returncode == 2
    lines = [ln for ln in result.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and message in lines[0], result.stderr
