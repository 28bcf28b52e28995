"""Bad input gets one clear line naming what is valid; presets parse and expand."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from gpgpu import workloads
from gpgpu.errors import GpgpuError
from gpgpu.harness import matrix
from gpgpu.workloads import get

ROOT = Path(__file__).resolve().parent.parent


def gpgpu(*args, cwd=ROOT, timeout=600):
    return subprocess.run([sys.executable, "-m", "gpgpu", *args], cwd=cwd, capture_output=True,
                          text=True, timeout=timeout)


@pytest.mark.parametrize("preset", ["quick", "cpu", "gpu"])
def test_presets_load_and_expand(preset):
    m = matrix.load(matrix.preset(preset))
    cells = matrix.expand(m, ["opencl:a:b", "glsl:c:d", "warp:cpu", "numpy:cpu", "jax:cpu"], matrix.Selection())
    assert cells
    variants = {c.variant for c in cells if c.workload == "reduce"}
    assert {"tree-local", "coarsened", "library"} <= variants
    assert len({c.key() for c in cells}) == len(cells)


@pytest.mark.parametrize("preset", sorted(p.stem for p in matrix.PRESET_DIR.glob("*.toml")))
def test_every_preset_expands_on_cpu_and_gpu_devices(preset):
    """Every value of every preset is one its axis accepts (a typo fails here, not on the GPU box)."""
    slugs = ["opencl:a:b", "glsl:c:d", "warp:cpu", "numpy:cpu", "jax:cpu", "opencl:nvidia:h100", "warp:cuda:0",
             "cupy:cuda:0"]
    assert matrix.expand(matrix.load(matrix.preset(preset)), slugs, matrix.Selection())


def test_set_override_replaces_an_axis_everywhere():
    m = matrix.load(matrix.preset("quick"))
    sel = matrix.Selection(variants=["tree-local"], overrides={"n": ["2^10"], "local_size": ["96"]})
    cells = matrix.expand(m, ["opencl:a:b"], sel)
    assert {c.p["n"] for c in cells} == {1024} and {c.p["local_size"] for c in cells} == {96}


def test_matrix_file_errors_name_the_valid_keys(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[[reduce]]\nflavour = ['x']\n")
    with pytest.raises(GpgpuError, match="unknown key .flavour.; valid: variants, backends, skip, n"):
        matrix.load(bad)
    bad.write_text("[[reduce]\n")
    with pytest.raises(GpgpuError, match="not valid TOML"):
        matrix.load(bad)
    bad.write_text("[[blur2]]\n")
    valid = ", ".join(["measure", *workloads.names()])
    with pytest.raises(GpgpuError, match=f"unknown table \\[blur2\\]; valid: {valid}"):
        matrix.load(bad)
    bad.write_text("[[reduce]]\nn = ['2^40']\n")
    with pytest.raises(GpgpuError, match="out of range"):
        matrix.expand(matrix.load(bad), ["opencl:a:b"], matrix.Selection())


@pytest.mark.parametrize("args, message", [
    (["run", "--workload", "reduse"], "unknown workload 'reduse'; valid: " + ", ".join(workloads.names())),
    (["run", "--variant", "warp-magic"], "unknown variant 'warp-magic'; valid: atomic"),
    (["run", "--backend", "cuda"], "unknown backend 'cuda'; valid: opencl, glsl, warp"),
    (["run", "--device", "opencl:amd"], "unknown device 'opencl:amd'; valid: "),
    (["run", "--set", "op=mean"], "unknown value for axis op: 'mean'; valid: sum, min, max, dot"),
    (["run", "--set", "colour=red"], "unknown axis 'colour'; valid: "),
    (["run", "--set", "local_size=4096"], "local_size=4096 out of range; valid: integers 1..1024"),
    (["run", "--matrix", "nowhere.toml"], "matrix file nowhere.toml does not exist"),
    (["show", "nowhere.sqlite"], "no results database at nowhere.sqlite"),
    (["show", "garbage"], "RUN must be latest, latest:KIND (KIND: run, import or verify), a run id, or file.sqlite[#id]"),
])
def test_bad_input_is_one_line_naming_what_is_valid(args, message, tmp_path):
    result = gpgpu(*args, "--db", str(tmp_path / "r.sqlite")) if args[0] == "run" else gpgpu(*args)
    assert result.returncode == 2, result.stderr
    lines = [ln for ln in result.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, result.stderr
    assert message in lines[0]


def test_devices_lists_backends_with_reasons():
    result = gpgpu("devices", "--json")
    assert result.returncode == 0, result.stderr
    import json

    found = json.loads(result.stdout)
    assert set(found) >= {"opencl", "glsl", "warp", "jax", "numpy"}
    for name, entry in found.items():
        assert entry["reason"] or entry["devices"], name
        for d in entry["devices"]:
            assert d["slug"].startswith(name + ":") and d["timer"] and d["fingerprint"]


def test_every_spec_axis_default_is_valid():
    spec = get("reduce")
    for axis in spec.axes.values():
        assert axis.parse_many(axis.default) == axis.default


def test_ignored_axes_run_the_first_value_and_skip_the_rest():
    m = matrix.load(matrix.preset("quick"))
    sel = matrix.Selection(variants=["tree-local"], overrides={"n": ["2^12"], "op": ["sum"],
                                                               "local_size": ["64", "128"]})
    cells = matrix.expand(m, ["warp:cpu", "opencl:a:b"], sel)
    skips = matrix.planned_skips(cells, {"warp:cpu": {"local_size": "one thread"}})
    skipped = [c for c in cells if c.key() in skips]
    assert [(c.device, c.p["local_size"]) for c in skipped] == [("warp:cpu", 128)]
    assert skips[skipped[0].key()] == "one thread"


def test_sweeps_can_record_their_cells_as_skipped_with_a_reason():
    m = matrix.load(matrix.preset("cpu"))
    skips = matrix.sweep_skips(m, ["opencl:a:b"], matrix.Selection())
    assert skips and all("above radius 8" in why for why in skips.values())
    assert all("blur/direct-2d" in key and "radius=16" in key for key in skips)


def test_a_cell_another_sweep_measures_is_not_skipped():
    m = matrix.load(matrix.preset("cpu"))
    forced = matrix.Selection(overrides={"radius": ["8"]})  # the skip sweep's radius 16 becomes 8
    assert not matrix.sweep_skips(m, ["opencl:a:b"], forced)
