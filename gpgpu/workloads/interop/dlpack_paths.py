"""Warp <-> JAX / NumPy / CuPy: by DLPack (the consumer gets a view of the producer's memory) or
staged (a copy through host memory, the twin it is measured against). The source is a Warp array
holding the input; `back` hands the destination back to Warp."""

from __future__ import annotations

from typing import Any

import numpy as np

from gpgpu.errors import Skip
from gpgpu.workloads.interop import peers
from interop import dlpack, staged
from interop.pointers import data_pointer


class PeerSide:
    """How one peer API makes an array from host memory and gives one back."""

    def __init__(self, peer: str, device):
        self.peer = peer
        self.jax_device = peers.jax_device(device.dev) if peer == "jax" else None
        if peer == "cupy":
            peers.require_cupy()

    def from_host(self, host: np.ndarray) -> Any:
        if self.peer == "jax":
            return staged.jax_from_host(host, self.jax_device)
        if self.peer == "cupy":
            return staged.cupy_from_host(host)
        return np.array(host, copy=True)

    def to_host(self, array) -> np.ndarray:
        """Host memory holding the array's values: a view where it is host memory already."""
        if self.peer == "jax":
            return staged.jax_to_host(array)
        if self.peer == "cupy":
            return staged.cupy_to_host(array)
        return array


READ_ONLY_ROUND_TRIP = ("np.from_dlpack gives a read-only array and NumPy exports no read-only array by DLPack: "
                        "the NumPy view of a Warp array cannot be handed back (direction=back starts from a "
                        "NumPy array of its own)")


class WarpPeerPath:
    def __init__(self, device, x: np.ndarray, peer: str, mode: str, direction: str):
        reason = dlpack.unavailable(peer, device.is_cuda)
        if reason:
            raise Skip(reason)
        if peer == "numpy" and mode == "dlpack" and direction == "both":
            raise Skip(READ_ONLY_ROUND_TRIP)
        self.device, self.x, self.peer, self.mode = device, x, peer, mode
        self.side = PeerSide(peer, device)
        self.source = device.empty((x.size,), np.float32)
        staged.host_to_warp(x, self.source)
        self.destination: Any = None
        self.returned = device.empty((x.size,), np.float32)
        device.fill(self.returned, np.nan)
        self.stage = staged.pinned_like(self.source)  # staged: the host copy (pinned on CUDA)
        device.synchronize()

    def forward(self) -> None:
        if self.mode == "dlpack":
            self.destination = dlpack.TO_PEER[self.peer](self.source)
            return
        if self.peer == "numpy":  # the host copy is the NumPy array
            self.destination = staged.warp_to_host(self.source, self.stage)
            return
        host = staged.host_view(self.source)  # warp:cpu: its own memory, the one copy is the peer's
        if host is None:
            host = staged.warp_to_host(self.source, self.stage)
        self.destination = self.side.from_host(host)

    def back(self) -> None:
        if self.mode == "dlpack":
            self.returned = dlpack.FROM_PEER[self.peer](self.destination)
            return
        staged.host_to_warp(self.side.to_host(self.destination), self.returned)

    def place_destination(self) -> None:
        self.destination = self.side.from_host(self.x)

    def arrived(self) -> dict[str, np.ndarray]:
        self.device.synchronize()
        forward = np.array(self.side.to_host(self.destination), np.float32, copy=True)
        return {"forward": forward, "back": self.returned.numpy().copy()}

    def sharing(self, legs: tuple[str, ...]) -> dict[str, np.ndarray]:
        """Per leg: the two arrays' data pointers equal, and a write through the Warp side (or
        NumPy's) read back through the other."""
        pairs = {"forward": (self.source, self.destination), "back": (self.returned, self.destination)}
        same, seen = [], []
        for leg in legs:
            warp_side, peer_side = pairs[leg]
            same.append(data_pointer(warp_side) == data_pointer(peer_side))
            seen.append(dlpack.mutation_seen(warp_side, peer_side))
        return {"same_pointer": np.array(same), "mutation_seen": np.array(seen)}
