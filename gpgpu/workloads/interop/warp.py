"""The paths a Warp device times: GL <-> Warp, Warp <-> JAX / NumPy / CuPy, image -> Warp array,
and the particle pipeline stepped in Warp. The other side is opened by peers.py."""

from __future__ import annotations

from gpgpu.workloads.interop import WORKLOAD, mode_of, peer_of, peers
from gpgpu.workloads.interop.dlpack_paths import WarpPeerPath
from gpgpu.workloads.interop.gl_paths import GLWarpPath
from gpgpu.workloads.interop.handoff import buffer_launch
from gpgpu.workloads.interop.pictures import warp_launch
from gpgpu.workloads.interop.pipeline import pipeline_launch
from gpgpu.workloads.spec import Cell, Launch


def setup_gl(cell: Cell, device, inputs) -> Launch:
    mode = mode_of(WORKLOAD.variant(cell.variant))
    path = GLWarpPath(device, peers.gl_device(), inputs["x"], mode)
    return buffer_launch(cell, path, shape={"gl": path.gl.info.name})


def setup_peer(cell: Cell, device, inputs) -> Launch:
    variant = WORKLOAD.variant(cell.variant)
    mode = mode_of(variant)
    path = WarpPeerPath(device, inputs["x"], peer_of(variant), mode, cell.p["direction"])
    return buffer_launch(cell, path, zero_copy=mode == "dlpack")


IMPLEMENTATIONS = {
    "gl-warp-registered": setup_gl, "gl-warp-staged": setup_gl,
    "warp-jax-dlpack": setup_peer, "warp-jax-staged": setup_peer,
    "warp-numpy-dlpack": setup_peer, "warp-numpy-staged": setup_peer,
    "warp-cupy-dlpack": setup_peer, "warp-cupy-staged": setup_peer,
    "image-warp": warp_launch,
    "particles-gl-vbo": pipeline_launch,
}
UNSUPPORTED: dict[str, str] = {}
