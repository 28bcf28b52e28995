"""The CuPy baselines of conv2d-layer and mlp share their layer code with NumPy's (written once for
any NumPy-like module). This machine has no CUDA, so their host logic runs here on NumPy standing
in for CuPy: the same calls, the same buffers, checked against the float64 reference. On the box
the real CuPy runs them; what this cannot test is cuBLAS itself."""

from __future__ import annotations

import contextlib
import types

import numpy as np
import pytest

from gpgpu.workloads import get
from gpgpu.workloads.spec import Cell


class NumpyAsCupy(types.ModuleType):
    """numpy under CuPy's extra names: cuda.Device(i) as a context, asnumpy."""

    def __init__(self):
        super().__init__("numpy_as_cupy")
        self.cuda = types.SimpleNamespace(Device=lambda index: contextlib.nullcontext())
        self.asnumpy = lambda a: np.array(a, copy=True)

    def __getattr__(self, name):
        return getattr(np, name)


DEVICE = types.SimpleNamespace(cupy=NumpyAsCupy(), index=0)


def library_cell(workload: str, **params) -> Cell:
    spec = get(workload)
    values = {a: params.get(a, spec.axes[a].default[0]) for a in spec.variant_axes("library")}
    return Cell(workload, "library", "cupy:cuda:0", tuple(values.items()))


def run_cupy_path(c: Cell):
    spec = get(c.workload)
    inputs = spec.make_inputs(c.p, np.random.default_rng(7))
    launch = spec.implementations("cupy").IMPLEMENTATIONS["library"](c, DEVICE, inputs)
    launch.run()
    launch.end_to_end()
    return spec.check(c, inputs, spec.reference(c.p, inputs), launch.outputs())


@pytest.mark.parametrize("layout, kernel", [("nchw", 3), ("nhwc", 5)])
def test_conv2d_layer_cupy_path_matches_the_reference(layout, kernel):
    c = library_cell("conv2d-layer", batch=2, channels=3, filters=5, height=9, width=7, kernel=kernel, layout=layout)
    verdict = run_cupy_path(c)
    assert verdict.ok, verdict.detail


@pytest.mark.parametrize("batch", [1, 37])
def test_mlp_cupy_path_matches_the_reference(batch):
    verdict = run_cupy_path(library_cell("mlp", batch=batch))
    assert verdict.ok, verdict.detail


class DeviceOnlyArray:
    """A CuPy-like array: no implicit conversion to NumPy (CuPy raises TypeError), .get() copies."""

    def __init__(self, values):
        self.values = np.asarray(values, np.float32)

    def __getitem__(self, index):
        return DeviceOnlyArray(self.values[index])

    def get(self):
        return self.values.copy()

    def __array__(self, *args, **kwargs):
        raise TypeError("Implicit conversion to a NumPy array is not allowed. Please use `.get()`")


def test_the_mutation_probe_reads_a_cupy_element_through_get():
    """The H100's verify failed every warp-cupy cell: read_element converted implicitly."""
    from interop.dlpack import read_element

    assert read_element(DeviceOnlyArray([1.0, 2.5, 3.0]), 1) == np.float32(2.5)
