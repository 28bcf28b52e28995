"""The device workers of one run share the float64 references they would each compute: computed
once where it is slow, loaded by the others, never where it is cheap, and the run's folder goes
when the run ends."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np

from gpgpu import workloads
from gpgpu.harness import shared_references
from gpgpu.harness.shared_references import SharedReferences
from gpgpu.harness.worker import InputCache
from gpgpu.workloads.spec import Cell

ROOT = Path(__file__).resolve().parent.parent


def counting(values):
    calls = []

    def compute():
        calls.append(1)
        return {"x": np.array(values, np.float64)}

    return compute, calls


def test_a_slow_reference_is_computed_once_for_every_worker(tmp_path, monkeypatch):
    monkeypatch.setattr(shared_references, "MIN_SECONDS", 0.0)
    compute, calls = counting([1.0, 2.5])
    first = SharedReferences(str(tmp_path)).get([7, 1], ("blur", (("size", 64),)), compute)
    second = SharedReferences(str(tmp_path)).get([7, 1], ("blur", (("size", 64),)), compute)
    assert len(calls) == 1 and np.array_equal(first["x"], second["x"])
    SharedReferences(str(tmp_path)).get([7, 2], ("blur", (("size", 64),)), compute)  # another seed
    SharedReferences(str(tmp_path)).get([7, 1], ("blur", (("size", 128),)), compute)  # another state
    assert len(calls) == 3
    assert not list(tmp_path.glob("*.partial"))


def test_a_cheap_reference_is_not_stored_and_nothing_is_shared_without_a_folder(tmp_path):
    compute, calls = counting([3.0])
    for folder in (str(tmp_path), None, str(tmp_path / "gone")):
        SharedReferences(folder).get([1, 1], ("reduce", ()), compute)
        SharedReferences(folder).get([1, 1], ("reduce", ()), compute)
    assert len(calls) == 6 and not list(tmp_path.iterdir())


def test_an_unreadable_file_is_computed_again(tmp_path, monkeypatch):
    monkeypatch.setattr(shared_references, "MIN_SECONDS", 0.0)
    compute, calls = counting([4.0])
    shared = SharedReferences(str(tmp_path))
    shared.get([1, 1], ("scan", ()), compute)
    [stored] = tmp_path.iterdir()
    stored.write_bytes(b"not a pickle")
    assert shared.get([1, 1], ("scan", ()), compute)["x"][0] == 4.0 and len(calls) == 2


def test_two_workers_input_caches_draw_the_same_inputs_and_share_the_reference(tmp_path, monkeypatch):
    monkeypatch.setattr(shared_references, "MIN_SECONDS", 0.0)
    spec = workloads.get("reduce")
    calls = []
    original = type(spec).reference

    def reference(self, params, inputs):
        calls.append(1)
        return original(self, params, inputs)

    monkeypatch.setattr(type(spec), "reference", reference)
    params = {a: spec.axes[a].default[0] for a in spec.variant_axes("tree-local")}
    params["n"] = 1000
    got = []
    for device in ("numpy:cpu", "warp:cpu"):  # two workers of one run: the same seed, the same folder
        cell = Cell("reduce", "tree-local", device, tuple(params.items()))
        got.append(InputCache(42, SharedReferences(str(tmp_path))).get(spec, cell))
    (inputs_a, reference_a, seed_a), (inputs_b, reference_b, seed_b) = got
    assert seed_a == seed_b and np.array_equal(inputs_a["x"], inputs_b["x"])
    assert len(calls) == 1 and reference_a.keys() == reference_b.keys()


def test_a_run_removes_its_folder_of_references(tmp_path):
    matrix = tmp_path / "m.toml"
    matrix.write_text('[[reduce]]\nvariants = ["library"]\nbackends = ["numpy"]\nn = ["2^12"]\n')
    env = {**os.environ, "TMPDIR": str(tmp_path / "tmp"), "PYTHONPATH": str(ROOT)}
    (tmp_path / "tmp").mkdir()
    made = subprocess.run([sys.executable, "-m", "gpgpu", "run", "--matrix", str(matrix), "--no-ceilings",
                           "--db", str(tmp_path / "r.sqlite")], capture_output=True, text=True, env=env, timeout=600)
    assert made.returncode == 0, made.stderr
    assert "1 verified" in made.stdout
    assert not list((tmp_path / "tmp").glob("gpgpu-references-*"))
