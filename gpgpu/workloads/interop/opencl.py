"""The paths an OpenCL device times: GL <-> OpenCL (sharing or staged), image -> OpenCL image, and
the particle pipeline stepped in OpenCL. Every run is bracketed by markers on the queue the
hand-off uses, so the profiling timer spans its host-side legs too."""

from __future__ import annotations

from gpgpu.workloads.interop import WORKLOAD, mode_of, peers
from gpgpu.workloads.interop.gl_paths import GLCLPath
from gpgpu.workloads.interop.handoff import buffer_launch, opencl_bracket
from gpgpu.workloads.interop.pictures import cl_image_launch
from gpgpu.workloads.interop.pipeline import pipeline_launch
from gpgpu.workloads.spec import Cell, Launch


def setup_gl(cell: Cell, device, inputs) -> Launch:
    path = GLCLPath(device, peers.gl_device(), inputs["x"], mode_of(WORKLOAD.variant(cell.variant)))
    return buffer_launch(cell, path, bracket=opencl_bracket(path.queue), shape={"gl": path.gl.info.name})


IMPLEMENTATIONS = {"gl-cl-sharing": setup_gl, "gl-cl-staged": setup_gl, "image-cl-image": cl_image_launch,
                   "particles-gl-vbo": pipeline_launch}
UNSUPPORTED: dict[str, str] = {}
