"""Devices measured side by side on one host: grouped by the hardware they share (groups.py),
groups in parallel and a group's devices one after another, `all` forcing overlap with a warning
in the provenance, and every measured cell naming the devices that were busy during it."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from gpgpu import plugins
from gpgpu.harness import matrix as matrix_mod
from gpgpu.harness import runner
from gpgpu.harness.executors.busy import BusyBoard
from gpgpu.harness.executors.groups import device_groups, physical_units, shared_hardware_warning
from gpgpu.harness.results import load, parse_run_ref

HERE = Path(__file__).resolve().parent

# two GPUs of one model told apart by their PCI bus ids: a plugin of the test's own on the null backend
TWIN_PLUGIN = '''
import null_plugin, types
from gpgpu import backends

class TwinGPU(null_plugin.NullDevice):
    def __init__(self, index):
        super().__init__()
        self.info.slug, self.info.backend, self.info.kind = f"twin:gpu{index}", "twin", "gpu"
        self.info.name = "twin gpu"
        self.info.features = {"pci_bus_id": f"0000:0{index + 1}:00.0"}

twin = types.ModuleType("twin_backend")
twin.availability = lambda: None


class TwinCPU(null_plugin.NullDevice):  # a second device on this host's CPU, beside null:cpu
    def __init__(self):
        super().__init__()
        self.info.slug, self.info.backend = "twin:cpu", "twin"


twin.open_devices = lambda: [TwinGPU(0), TwinGPU(1), TwinCPU()]
backends.register("twin", twin, kernel=False)
null_plugin.FAULTS.implementations = lambda name: null_plugin.implementations if name in ("null", "twin") else None
'''
SLOW = """
[measure]
budget_s = 0.01
min_samples = 2
max_samples = 2
warmup = 0
end_to_end_budget_s = 0.0

[[faults]]
variants = ["slow", "wrong"]
n = [10, 20, 30, 40]
delay_ms = [80]
"""


def info(slug: str, kind: str = "cpu", hardware: str = "cpu:box", bus: str | None = None) -> dict:
    return {"slug": slug, "kind": kind, "hardware": hardware, "features": {"pci_bus_id": bus} if bus else {}}


CPU = [info("opencl:pocl:cpu"), info("glsl:mesa:llvmpipe"), info("warp:cpu")]


def test_devices_on_one_cpu_stay_serial_and_gpus_told_apart_run_side_by_side():
    gpus = [info("warp:cuda:0", "gpu", "gpu:h100", "0000:01:00.0"),
            info("warp:cuda:1", "gpu", "gpu:h100", "0000:02:00.0"),
            info("opencl:nvidia:h100", "gpu", "gpu:h100", "0000:01:00.0")]
    assert device_groups(CPU, "auto") == [[d["slug"] for d in CPU]]
    assert device_groups(CPU + gpus, "auto") == [[d["slug"] for d in CPU], ["warp:cuda:0", "opencl:nvidia:h100"],
                                                 ["warp:cuda:1"]]
    assert device_groups(CPU + gpus, "none") == [[d["slug"] for d in CPU + gpus]]
    assert device_groups(CPU, "all") == [[d["slug"]] for d in CPU]


def test_gpus_that_cannot_be_told_apart_share_one_unit():
    # one device of the model reports no bus id: which GPU it is is unknown, so none overlap
    gpus = [info("warp:cuda:0", "gpu", "gpu:h100", "0000:01:00.0"), info("glsl:nvidia:h100", "gpu", "gpu:h100")]
    assert len(set(physical_units(gpus).values())) == 1
    assert device_groups(gpus, "auto") == [["warp:cuda:0", "glsl:nvidia:h100"]]


def test_all_on_shared_hardware_is_a_warning_and_auto_is_not():
    groups = device_groups(CPU, "all")
    warning = shared_hardware_warning(CPU, groups)
    assert "share cpu:box" in warning and "warp:cpu" in warning
    assert shared_hardware_warning(CPU, device_groups(CPU, "auto")) is None


def test_the_busy_board_names_every_device_seen_during_a_cell():
    board = BusyBoard()
    board.begin("a")
    board.begin("b")  # b starts while a runs
    assert board.end("b") == ["a"]
    board.begin("c")  # c arrives after b left, still during a
    assert board.end("a") == ["b", "c"]
    assert board.end("c") == ["a"]


@pytest.fixture
def plugin_env(tmp_path, monkeypatch):
    (tmp_path / "twin_plugin.py").write_text(TWIN_PLUGIN)
    monkeypatch.setenv("GPGPU_PLUGINS", "null_plugin,twin_plugin")
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join(filter(None, [str(HERE), str(tmp_path),
                                                                   os.environ.get("PYTHONPATH")])))
    monkeypatch.syspath_prepend(str(tmp_path))
    plugins.load()
    return tmp_path


def run(tmp_path: Path, name: str, parallel: str, devices: list[str]) -> dict:
    path = tmp_path / "slow.toml"
    path.write_text(SLOW)
    matrix = matrix_mod.load(path)
    measure = dict(matrix.measure)
    db = tmp_path / f"{name}.sqlite"
    options = runner.RunOptions(database=str(db), measure=measure, timeout_s=60, ceilings=False, parallel=parallel)
    run_id = runner.run(matrix, matrix_mod.Selection(workloads=["faults"], devices=devices), options,
                        ["run", "--parallel", parallel])
    return load(parse_run_ref(f"{db}#{run_id}"))


def measured(run: dict) -> list[dict]:
    return [c for c in run["cells"] if c["status"] != "skipped"]


def test_two_gpus_run_side_by_side_in_one_run(plugin_env):
    done = run(plugin_env, "twin", "auto", ["twin:gpu0", "twin:gpu1"])
    assert done["status"] == "complete" and len(done["cells"]) == 16
    assert {c["device"] for c in done["cells"]} == {"twin:gpu0", "twin:gpu1"}
    execution = done["provenance"]["executions"][0]
    assert execution["groups"] == [["twin:gpu0"], ["twin:gpu1"]] and "warning" not in execution
    overlapped = [c for c in measured(done) if c["detail"]["concurrent_with"]]
    assert overlapped, "the two GPUs never measured at the same time"
    assert all(c["detail"]["concurrent_with"] == [other] for c in overlapped
               for other in {"twin:gpu0", "twin:gpu1"} - {c["device"]})


def test_devices_sharing_the_cpu_overlap_only_when_forced(plugin_env):
    serial = run(plugin_env, "auto", "auto", ["null:cpu", "twin:cpu"])
    forced = run(plugin_env, "all", "all", ["null:cpu", "twin:cpu"])
    verdicts = lambda r: {c["key"]: c["status"] for c in r["cells"]}  # noqa: E731
    assert verdicts(serial) == verdicts(forced) and len(verdicts(serial)) == 16
    # both run on this host's CPU: auto keeps them one after another, and says nothing
    auto = serial["provenance"]["executions"][0]
    assert auto["groups"] == [["null:cpu", "twin:cpu"]] and "warning" not in auto
    assert all(c["detail"]["concurrent_with"] == [] for c in measured(serial))
    # all runs them at once: the provenance warns, and the cells name who was busy beside them
    everything = forced["provenance"]["executions"][0]
    assert everything["groups"] == [["null:cpu"], ["twin:cpu"]]
    assert "null:cpu, twin:cpu share cpu:" in everything["warning"]
    assert any(c["detail"]["concurrent_with"] for c in measured(forced))
