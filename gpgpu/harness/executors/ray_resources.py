"""The Ray custom resources that tie a cell to a node holding its device (no ray import here:
`gpgpu ray-node` prints them on a machine without a cluster yet).

Every node advertises, for each device it has, `gpgpu-dev-<class>: 1`, and for each physical unit
its devices run on (groups.py), `gpgpu-unit-<unit>: 1`. A cell's task asks for its device's
resource, so it runs only where that device is, one cell at a time per device and node; and,
unless `--parallel all`, for its unit's, so the devices sharing one CPU or one GPU of a node take
turns as they do locally. The class leaves the host out of the device's fingerprint (slug, name,
driver, compute units): identical machines advertise the same names, which is what lets a lost
node's cells run again on another. The unit's name leaves the host out for the same reason."""

from __future__ import annotations

import hashlib
import json
import re
from typing import Any

from gpgpu.harness.executors.groups import physical_units

DEVICE_PREFIX = "gpgpu-dev-"
UNIT_PREFIX = "gpgpu-unit-"


def device_class(info: dict[str, Any]) -> str:
    """The device's fingerprint without its host: the same on every identical machine."""
    basis = [info["slug"], info.get("name"), info.get("driver_version"), info.get("compute_units")]
    return hashlib.sha1(json.dumps(basis).encode()).hexdigest()[:16]


def device_resource(info: dict[str, Any]) -> str:
    return DEVICE_PREFIX + device_class(info)


def unit_resource(unit: str) -> str:
    """`cpu:<host>` is every machine's CPU: one name for all; a GPU unit names no host already."""
    hostless = "cpu" if unit.startswith("cpu:") else unit
    return UNIT_PREFIX + re.sub(r"[^a-z0-9.]+", "-", hostless.lower()).strip("-")


def node_resources(devices: list[dict[str, Any]]) -> dict[str, float]:
    """What a node with these devices advertises (`ray start --resources`)."""
    resources = {device_resource(d): 1.0 for d in devices}
    resources.update({unit_resource(u): 1.0 for u in physical_units(devices).values()})
    return resources


def task_resources(info: dict[str, Any], unit: str, parallel: str) -> dict[str, float]:
    """What one cell of this device asks for."""
    wanted = {device_resource(info): 1.0}
    if parallel != "all":
        wanted[unit_resource(unit)] = 1.0
    return wanted


def advertises(node_resources_: dict[str, float], wanted: dict[str, float]) -> bool:
    return all(node_resources_.get(name, 0) >= amount for name, amount in wanted.items())


def ray_start_command(devices: list[dict[str, Any]], address: str | None) -> list[str]:
    """The `ray start` line for a node with these devices: a worker joining `address`, else a head."""
    where = ["--address", address] if address else ["--head"]
    return ["ray", "start", *where, "--resources", json.dumps(node_resources(devices), sort_keys=True)]
