"""`gpgpu merge` joins databases of several machines: every run copied whole under a new id with
its provenance (and where it came from), nothing folded together, a merge repeated adds nothing,
another schema refused in one line; `gpgpu machines` sets the machines' best cells side by side."""

from __future__ import annotations

import io
import sqlite3
from pathlib import Path

import pytest

from gpgpu.commands.merge import machines_table, main_merge
from gpgpu.errors import GpgpuError
from gpgpu.harness.merge import merge
from gpgpu.harness.results import Results, RunRef, load
from gpgpu.workloads.spec import Cell, Traffic


def verified(median: float) -> dict:
    return {"status": "verified", "reason": "", "timer": "wall", "samples": [median * 0.9, median, median * 1.1],
            "stats": {"median": median, "min": median * 0.9, "iqr": median * 0.2, "rel_noise": 0.01, "n": 3}}


def cell(variant: str, n: int = 4096) -> Cell:
    return Cell("reduce", variant, "numpy:cpu", (("n", n), ("op", "sum"), ("data", "normal"),
                                                 ("host_memory", "copy")))


def machine_db(path: Path, host: str, runs: list[dict[str, float]]) -> Path:
    """A database as `gpgpu run` on `host` leaves it: per run, cells variant -> median seconds."""
    results = Results(path)
    for medians in runs:
        run = results.start_run("gpgpu run --quick", 1234, {"source": "quick"}, {"host": host, "cpu": f"{host} cpu"})
        results.add_device(run, {"slug": "numpy:cpu", "backend": "numpy", "hardware": f"cpu:{host}",
                                 "fingerprint": f"fp-{host}", "name": "cpu"})
        for variant, median in medians.items():
            results.add_cell(run, cell(variant), verified(median), Traffic(4 * 4096, 4, 4096))
        results.add_cell(run, cell("library", 8), {"status": "failed", "reason": "on purpose"}, None)
        results.finish_run(run, "complete")
    results.close()
    return path


def all_runs(db: Path) -> list[dict]:
    results = Results(db, readonly=True)
    ids = results.run_ids()
    results.close()
    return [load(RunRef(db, i)) for i in ids]


def strip(cell: dict) -> dict:
    return {k: v for k, v in cell.items() if k not in ("id", "run_id")}


def test_every_run_keeps_its_cells_and_provenance_under_a_new_id(tmp_path):
    a = machine_db(tmp_path / "alpha.sqlite", "alpha", [{"library": 2e-3}, {"library": 1e-3}])
    b = machine_db(tmp_path / "beta.sqlite", "beta", [{"library": 4e-3}])
    out = tmp_path / "all.sqlite"
    merged = merge([a, b], out)
    assert [(Path(s).name, old, new) for s, old, new in merged.copied] == [
        ("alpha.sqlite", 1, 1), ("alpha.sqlite", 2, 2), ("beta.sqlite", 1, 3)]
    sources = [*all_runs(a), *all_runs(b)]
    joined = all_runs(out)
    assert len(joined) == 3 and merged.cells == sum(len(r["cells"]) for r in sources) == 6
    for before, after in zip(sources, joined):
        assert [strip(c) for c in after["cells"]] == [strip(c) for c in before["cells"]]  # samples, status, reason
        assert {k: v for k, v in after["provenance"].items() if k != "merged_from"} == before["provenance"]
        assert after["provenance"]["merged_from"]["run_id"] == before["id"]
        assert after["devices"] == before["devices"]
        assert (after["started"], after["status"], after["command"]) == (before["started"], before["status"],
                                                                       before["command"])
    assert {r["provenance"]["host"] for r in joined} == {"alpha", "beta"}


def test_merging_again_adds_nothing_and_says_so(tmp_path):
    a = machine_db(tmp_path / "alpha.sqlite", "alpha", [{"library": 2e-3}])
    b = machine_db(tmp_path / "beta.sqlite", "beta", [{"library": 4e-3}])
    out = tmp_path / "all.sqlite"
    main_merge([str(a)], str(out), io.StringIO())
    said = io.StringIO()
    main_merge([str(a), str(b)], str(out), said)
    assert len(all_runs(out)) == 2
    assert "alpha.sqlite#1 is already" in said.getvalue() and "1 runs (2 cells) merged" in said.getvalue()


def test_another_schema_is_refused_in_one_line_before_anything_is_written(tmp_path):
    a = machine_db(tmp_path / "alpha.sqlite", "alpha", [{"library": 2e-3}])
    old = machine_db(tmp_path / "old.sqlite", "old", [{"library": 2e-3}])
    with sqlite3.connect(old) as con:
        con.execute("UPDATE meta SET value='999' WHERE key='schema_version'")
    out = tmp_path / "all.sqlite"
    with pytest.raises(GpgpuError, match="schema 999") as raised:
        merge([a, old], out)
    assert "\n" not in str(raised.value)
    assert not out.exists()
    with pytest.raises(GpgpuError, match="is the output too"):
        merge([a], a)


def test_the_machines_table_sets_each_machines_best_cell_side_by_side(tmp_path):
    a = machine_db(tmp_path / "alpha.sqlite", "alpha", [{"library": 2e-3, "coarsened": 1e-3}])
    b = machine_db(tmp_path / "beta.sqlite", "beta", [{"library": 4e-3, "coarsened": 8e-3}])
    out = tmp_path / "all.sqlite"
    merge([a, b], out)
    lines = machines_table(all_runs(out), "reduce").splitlines()
    rows = [line for line in lines[1:] if "numpy:cpu" in line]
    assert len(rows) == 2  # one per machine: the best cell only, the failed one never
    # fastest first: alpha's coarsened at 1 ms, then beta's library at 4 ms (its coarsened is slower)
    assert rows[0].split()[4:7] == ["alpha", "numpy:cpu", "coarsened"] and rows[0].split()[7] == "1"
    assert rows[1].split()[4:7] == ["beta", "numpy:cpu", "library"] and rows[1].split()[7] == "4"
