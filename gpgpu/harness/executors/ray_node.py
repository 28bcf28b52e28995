"""`gpgpu ray-node`: make this machine a node of a gpgpu Ray cluster. It lists the devices here
(as `gpgpu devices --json` does) and prints, or runs, the `ray start` line that advertises them
(ray_resources.py); `--json` prints the resources alone."""

from __future__ import annotations

import json
import shlex
import subprocess

from gpgpu.errors import GpgpuError
from gpgpu.harness import runner
from gpgpu.harness.executors.ray_resources import node_resources, ray_start_command


def main(address: str | None, start: bool, as_json: bool, out) -> int:
    devices = runner.available_devices(runner.discover())
    if not devices:
        raise GpgpuError("no device here to advertise (see `gpgpu devices`)")
    if as_json:
        print(json.dumps(node_resources(devices), indent=1, sort_keys=True), file=out)
        return 0
    command = ray_start_command(devices, address)
    for info in devices:
        print(f"# {info['slug']}: {info['name']}", file=out)
    print(shlex.join(command), file=out)
    if not start:
        return 0
    try:
        return subprocess.run(command, check=False).returncode
    except FileNotFoundError:
        raise GpgpuError("`ray` is not on PATH: pip install 'gpgpu-bench[ray]'") from None
