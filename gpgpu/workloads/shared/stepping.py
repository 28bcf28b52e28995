"""The Launch of a one-step simulation cell (particles, sph): the input state uploaded into one
buffer pair, the step written into a second, poisoned pair (the ping-pong a simulation repeats),
and that pair read back. A stepper has upload(x, v), state(), poison(pair), enqueue(src, dst),
read(pair) and, where its launches are recorded once (Warp), commands(src, dst)."""

from __future__ import annotations

from typing import Any

from gpgpu.workloads.spec import Launch, Traffic


def step_launch(device, stepper, inputs: dict, own_traffic: Traffic, occupancy: dict[str, Any],
                launch_shape: dict[str, Any], recorded: bool = False) -> Launch:
    """`recorded`: the step's commands are built here (untimed; Warp loads its module then) and
    the timed run only calls them."""
    src = stepper.upload(inputs["x"], inputs["v"])
    dst = stepper.state()
    stepper.poison(dst)
    if recorded:
        commands = stepper.commands(src, dst)

        def run() -> None:
            for command in commands:
                command()
    else:
        def run():
            return stepper.enqueue(src, dst)
    device.synchronize()
    return Launch(run=run, outputs=lambda: stepper.read(dst), own_traffic=own_traffic, occupancy=occupancy,
                  launch_shape=launch_shape)
