"""Launch geometry every cloth implementation shares, so the three languages do the same work: the
kernels of a substep, the ping-pong of the state buffers, the compile-time constants (as float32
bit patterns, so every language uses the very values the reference does), the local tile of
stencil-local, and each variant's own traffic.

State: positions (x, y, z, inverse mass) and velocities (x, y, z, 0), 16 bytes a particle each, in
one of two layouts (the `layout` axis): aos, a float4 per particle (what OpenCL float4, GLSL std430
vec4 and wp.vec4 share; vec3 strides differ), or soa, four rows of n floats (x row, y row, z row,
w row). A GPU reads a particle's float4 in one 16-byte load; PoCL, which vectorises a kernel across
its work-items, wants the rows (llvmpipe measures faster with the float4s).
Substep 0 reads the initial buffers (never written), substep s > 0 reads pair (s - 1) % 2 and
writes pair s % 2: a cell's launch starts from the same state every time it runs, with no reset.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from gpgpu.errors import Skip
from gpgpu.workloads.cloth import model
from gpgpu.workloads.common import group_shape, require_local_size
from gpgpu.workloads.spec import Cell, Traffic

STATE_BYTES = 16  # one float4
HALO = 2  # bend springs reach two particles away
FLOPS_PER_SPRING = 34  # x_ij, v_ij (6), |x_ij| (6), 1/l, d (3), c, d . v_ij (5), k_e c + k_d dc/dt (3), f_s (3), +- (6)
FLOPS_PER_PARTICLE = 12  # the Euler step (the collider's projection not counted)
SPLIT_GROUP = 64  # work-group of the integrate pass that follows a stencil's force pass
FLOPS_PER_CONSTRAINT = 27  # xpbd: d (3), |d| (6), C, w_i + w_j + alpha~, dlambda (2), s, w s (2), +- d w s (12)
FLOPS_PER_XPBD_PARTICLE = 13  # xpbd: predict (v_y + g dt, x + v dt: 7), v = (p - x) 960 (6)


@dataclass(frozen=True)
class Plan:
    variant: str
    dim: int
    substeps: int
    collide: bool
    fused: bool  # force and integrate in one launch (gather forms); scatter is always two
    replay: bool
    soa: bool
    local_size: int  # the 1-D kernels' work-group (scatter, gather-csr, a split integrate)
    group: tuple[int, int]  # the 2-D stencils' work-group
    gravity: float

    @property
    def n(self) -> int:
        return self.dim * self.dim

    @property
    def springs(self) -> int:
        return model.spring_count(self.dim)

    @property
    def stencil(self) -> bool:
        return self.variant.startswith("stencil")

    @property
    def integrate_group(self) -> int:
        return self.local_size if not self.stencil else SPLIT_GROUP

    @property
    def xpbd(self) -> bool:
        return self.variant == "xpbd"

    @property
    def colours(self) -> int:
        return len(model.colouring(self.dim)[2]) - 1

    @property
    def launches_per_substep(self) -> int:
        if self.xpbd:
            return 2 + self.colours  # predict, the colours, the velocity update
        return 1 if self.fused else 2

    def grid_2d(self) -> tuple[int, int]:
        gx, gy = self.group
        return math.ceil(self.dim / gx), math.ceil(self.dim / gy)

    def launch_shape(self) -> dict:
        shape = {"particles": self.n, "springs": self.springs, "substeps": self.substeps,
                 "launches": self.substeps * self.launches_per_substep, "fused": self.fused,
                 "replay": self.replay, "layout": "soa" if self.soa else "aos", "gravity": self.gravity}
        if self.xpbd:
            offsets = model.colouring(self.dim)[2]
            shape.update(local_size=self.local_size, colours=self.colours, iterations=1,
                         colour_springs=[int(c) for c in offsets[1:] - offsets[:-1]])
        elif self.stencil:
            shape.update(group=list(self.group), grid=list(self.grid_2d()))
            if not self.fused:
                shape["integrate_group"] = SPLIT_GROUP
        else:
            shape["local_size"] = self.local_size
        if self.variant == "stencil-local":
            shape["tile"] = [self.group[0] + 2 * HALO, self.group[1] + 2 * HALO]
        return shape


def plan(cell: Cell, gravity: float = model.GRAVITY) -> Plan:
    p = cell.p
    scatter = cell.variant in ("scatter-atomic", "xpbd")  # never fused (xpbd: a launch per colour)
    fused = (not scatter) and p.get("fusion", "fused") == "fused"
    return Plan(cell.variant, p["dim"], p["substeps"], p["collider"] == "sphere", fused,
                p.get("launch", "each") == "replay", p.get("layout", "aos") == "soa", p.get("local_size", 128),
                tuple(int(v) for v in p.get("group", "32x4").split("x")), float(gravity))


def check_launch(pl: Plan, max_group: int | None, max_sizes: list[int] | None, local_limit: int | None,
                 what: str) -> int:
    """Skips a launch the device cannot take; returns the local memory it needs."""
    if pl.stencil:
        group_shape(f"{pl.group[0]}x{pl.group[1]}", max_group, max_sizes)
    if not pl.stencil or not pl.fused:
        require_local_size(pl.integrate_group if pl.stencil else pl.local_size, max_group, what)
    need = local_bytes(pl)
    if local_limit is not None and need > local_limit:
        raise Skip(f"stencil-local's tile of ({pl.group[0]} + 4) x ({pl.group[1]} + 4) positions and velocities "
                   f"needs {need} bytes of local memory; the device has {local_limit}")
    return need


def local_bytes(pl: Plan) -> int:
    """stencil-local's tile: positions and velocities of the group and its 2-wide halo, as float4
    (aos) or as six component rows (soa: x, y, z of each; a neighbour's w is never read)."""
    if pl.variant != "stencil-local":
        return 0
    per_particle = 2 * STATE_BYTES if not pl.soa else 6 * 4
    return per_particle * (pl.group[0] + 2 * HALO) * (pl.group[1] + 2 * HALO)


def bits(value: float) -> str:
    """A float32 as the hex of its bits, `0x3DCCCCCDu` (the kernels turn it back into the float:
    exactly the value the reference uses, with no decimal round trip)."""
    return f"0x{int(np.float32(value).view(np.uint32)):08X}u"


def constants(pl: Plan) -> dict[str, float]:
    """The float32 constants of the model (also what the Warp kernels take as arguments)."""
    centre, radius = model.sphere(pl.dim)
    return {"KE": model.KE, "KD": model.KD, "DT": model.DT, "GRAVITY": pl.gravity,
            "REST_STRUCT": model.REST[0], "REST_SHEAR": model.REST[1], "REST_BEND": model.REST[2],
            "SPHERE_X": float(centre[0]), "SPHERE_Y": float(centre[1]), "SPHERE_Z": float(centre[2]),
            "SPHERE_R": radius, "ALPHA_TILDE": model.ALPHA_TILDE, "INV_DT": float(model.INV_DT)}


def defines(pl: Plan) -> dict[str, object]:
    """What the OpenCL and GLSL kernels are compiled with (the entry and bindings come on top)."""
    out: dict[str, object] = {f"{k}_BITS": bits(v) for k, v in constants(pl).items()}
    out.update(DIM=pl.dim, N=pl.n, M=pl.springs, COLLIDE=int(pl.collide), SOA=int(pl.soa), LOCAL_SIZE=pl.local_size,
               GROUP_X=pl.group[0], GROUP_Y=pl.group[1], HALO=HALO)
    return out


def to_layout(state: np.ndarray, soa: bool) -> np.ndarray:
    """(n, 4) float32 -> the device layout: itself (aos) or its (4, n) rows (soa)."""
    state = np.asarray(state, np.float32)
    return np.ascontiguousarray(state.T if soa else state)


def from_layout(data: np.ndarray, n: int, soa: bool) -> np.ndarray:
    """The device layout, read back as flat or shaped floats -> (n, 4) float32."""
    data = np.asarray(data, np.float32).reshape(-1)
    return np.ascontiguousarray(data.reshape(4, n).T if soa else data.reshape(n, 4))


def pingpong(substeps: int) -> list[tuple[int, int]]:
    """(source, destination) of each substep: -1 the initial state, 0 and 1 the pair."""
    return [(-1 if s == 0 else (s - 1) % 2, s % 2) for s in range(substeps)]


def final(substeps: int) -> int:
    """The pair buffer holding the state after the last substep."""
    return (substeps - 1) % 2


def own_traffic(pl: Plan) -> Traffic:
    """Bytes a frame moves through global memory, counting each particle's own state once per
    launch (the neighbours' reads are assumed to hit the cache) plus what a variant adds: the CSR
    adjacency (4 bytes a row, 8 an edge), the spring list and its atomics (8 + 4 bytes a spring,
    each end's position and velocity read, 12 bytes of read-modify-write at each end), the forces
    of a split pass (written, then read and, for scatter, cleared)."""
    n, m, steps = pl.n, pl.springs, pl.substeps
    if pl.xpbd:
        # predict: x, v read, p written; each constraint: its pair and rest length, both ends' p read
        # and written; the velocity update: x, v, p read, p and v written
        read = 2 * STATE_BYTES * n + (8 + 4 + 2 * STATE_BYTES) * m + 3 * STATE_BYTES * n
        written = STATE_BYTES * n + 2 * STATE_BYTES * m + 2 * STATE_BYTES * n
        flops = steps * (FLOPS_PER_CONSTRAINT * m + FLOPS_PER_XPBD_PARTICLE * n)
        return Traffic(steps * read, steps * written, flops, kind="copy")
    state = 2 * STATE_BYTES * n
    read, written = state, state  # every substep reads and writes x and v
    if pl.variant == "gather-csr":
        read += 4 * (n + 1) + 8 * 2 * m
    if pl.variant == "scatter-atomic":
        read += 12 * m + 2 * 2 * STATE_BYTES * m + 2 * 12 * m + STATE_BYTES * n
        written += 2 * 12 * m + STATE_BYTES * n
    elif not pl.fused:
        written += STATE_BYTES * n
        read += STATE_BYTES * n + state  # the integrate pass reads the state again
    flops = steps * (FLOPS_PER_SPRING * m + FLOPS_PER_PARTICLE * n)
    return Traffic(steps * read, steps * written, flops, kind="copy")
