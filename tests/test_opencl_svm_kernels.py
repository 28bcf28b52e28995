"""On the H100 NVIDIA's OpenCL refused a cl_mem in a kernel argument that an SVM pointer had set
before (clEnqueueNDRangeKernel: INVALID_KERNEL_ARGS for every reduce/coarsened and scan/chunked
cell after the host_memory=svm one): a program's kernel keeps one kernel object for calls with SVM
pointers and one for calls without, and both kinds of call stay right in any order."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import open_all

from gpgpu import backends

COUNT = 256
PATTERN = (np.arange(COUNT, dtype=np.uint64) * 2654435761 % 2**32).astype(np.uint32) ^ np.uint32(7)


def opencl_device():
    reason = backends.availability("opencl")
    if reason:
        pytest.skip(f"opencl: {reason}")
    found = [d for slug, d in open_all().items() if slug.startswith("opencl:")]
    if not found:
        pytest.skip("no OpenCL device here")
    if not found[0].info.features.get("svm_coarse"):
        pytest.skip(f"{found[0].info.slug} has no coarse-grain SVM")
    return found[0]


def test_calls_with_and_without_svm_pointers_use_their_own_kernel_objects():
    import pyopencl as cl

    device = opencl_device()
    fill = device.build("transfer/transfer.cl", {}).kernel("fill_pattern")
    buffer = cl.Buffer(device.ctx, cl.mem_flags.READ_WRITE, 4 * COUNT)
    shared = cl.csvm_empty(device.ctx, (COUNT,), np.uint32)
    args = (np.uint32(COUNT), np.uint32(0), np.uint32(7))
    for target in ("buffer", "svm", "buffer", "svm"):  # a cl_mem after an SVM pointer: the H100's failure
        if target == "buffer":
            fill(device.queue, (COUNT,), None, buffer, *args).wait()
            got = np.empty(COUNT, np.uint32)
            cl.enqueue_copy(device.queue, got, buffer)
        else:
            fill(device.queue, (COUNT,), None, cl.SVM(shared), *args).wait()
            with cl.SVM(shared).map_ro(device.queue) as view:
                got = np.array(view)
        assert np.array_equal(got, PATTERN), target
    assert fill._for((cl.SVM(shared), *args)) is not fill._for((buffer, *args))
    assert fill._for((buffer, *args)) is fill.plain
    assert fill.function_name == "fill_pattern"  # anything else is the plain kernel's
