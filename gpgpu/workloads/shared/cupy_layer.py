"""A CuPy baseline's Launch for a layer object written for any NumPy-like module (conv2d-layer's
im2col layer, mlp's forward pass): `layer(x)` on the device, x uploaded once for the timed runs and
again for each end-to-end run, the result read back to the host."""

from __future__ import annotations

from typing import Any, Callable

from gpgpu.workloads.spec import Launch


def layer_launch(device, layer: Callable[[Any], None], x_host, result: Callable[[], Any], name: str,
                 launch_shape: dict) -> Launch:
    """`result()` is the layer's output array on the device; `name` its key in the outputs."""
    cp = device.cupy
    with cp.cuda.Device(device.index):
        x = cp.asarray(x_host)

    def run() -> None:
        with cp.cuda.Device(device.index):
            layer(x)

    def end_to_end() -> None:
        with cp.cuda.Device(device.index):
            layer(cp.asarray(x_host))
            cp.asnumpy(result())

    return Launch(run=run, outputs=lambda: {name: cp.asnumpy(result())}, end_to_end=end_to_end,
                  launch_shape=launch_shape)
