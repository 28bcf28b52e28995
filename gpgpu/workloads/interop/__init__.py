"""`interop`: hand-offs between the APIs, each beside its staged copy through host memory.

A variant is one path of data between two APIs; the cell's device is the API that owns the
timer (Warp for GL <-> Warp and the DLPack peers, OpenCL for GL <-> OpenCL, the image's target API,
the simulation's API for the particle pipeline), and the other side is opened inside setup, once
per worker process (gpgpu/workloads/interop/peers.py). The hand-offs themselves are the top-level
`interop` package's.

Buffers (n float32): `direction=forward` moves the source API's buffer into the destination's,
`back` the destination's into a second buffer of the source's, `both` one then the other. Every
buffer that arrives must equal the input bit for bit (the input holds -0.0, a denormal, inf and a
NaN with a payload at its end). A DLPack hand-off must also give the consumer the producer's very
memory: the same data pointer, and a value written through one side read back through the other;
its staged twin must not (different pointers: a copy really happened).

Images (n pixels, 2^ceil(log2(n)/2) wide, RGBA uint8 or float32): into the device object and back
out (timed), then written to a file through OpenImageIO and read again (PNG for rgba8, OpenEXR for
rgba32f): both must equal the source pixels exactly.

The particle pipeline (n particles): a step of free fall in OpenCL or Warp, the positions handed to
a GL vertex buffer by `strategy`, drawn as points into an offscreen framebuffer, read back and
written as PNG. `stage` picks what one timed run is (the step, the hand-off, the draw + read-back,
or the whole frame), so the hand-off's cost stands beside the step's. The vertex buffer must equal
the simulation's positions bit for bit, and the frame's lit pixels must be where the positions
project (within a pixel).
"""

from __future__ import annotations

import math
import zlib
from collections.abc import Mapping

import numpy as np

from gpgpu.workloads.axes import Axis
from gpgpu.workloads.spec import Cell, Check, Readout, Traffic, Variant, Work, Workload

PEERS = ("gl", "jax", "numpy", "cupy")  # the other side of a buffer path (traits)
MODES = ("registered", "sharing", "dlpack", "staged")  # how the data crosses (traits)
DIRECTIONS = ("forward", "back", "both")
PIXELS = {"rgba8": np.uint8, "rgba32f": np.float32}
STAGES = ("step", "handoff", "render", "frame")
STRATEGIES = ("staged", "registered", "sharing")
SPECIALS = np.array([-0.0, 1e-45, np.inf, np.nan], np.float32)  # must survive every hand-off
NAN_PAYLOAD = np.uint32(0x7FC0_1234)  # a quiet NaN with a payload: a byte copy keeps it, arithmetic need not

AXES = [
    Axis("n", "count", (2**18,), minimum=1, maximum=2**28,
         help="float32 values handed off; pixels of an image; particles of the pipeline"),
    Axis("direction", "str", ("both",), choices=DIRECTIONS,
         help="forward: source API -> destination API; back: destination -> source; both: there and back"),
    Axis("pixel", "str", ("rgba8",), choices=tuple(PIXELS), role="memory",
         help="image texels: RGBA uint8 (PNG) or RGBA float32 (OpenEXR)"),
    Axis("strategy", "str", ("staged",), choices=STRATEGIES, role="memory",
         help="how positions reach the vertex buffer: staged through the host, wp.RegisteredGLBuffer, "
              "cl_khr_gl_sharing"),
    Axis("stage", "str", ("frame",), choices=STAGES,
         help="what one timed run is: the simulation step, the hand-off, the draw + read-back, or all of a frame"),
    Axis("frame", "int", (256,), minimum=16, maximum=8192, help="the offscreen frame's side in pixels"),
]


def _buffer(name: str, peer: str, mode: str, what: str) -> Variant:
    return Variant(name, what, ("direction",), traits=frozenset({peer, mode}))


VARIANTS = [
    _buffer("gl-warp-registered", "gl", "registered",
            "GL buffer <-> Warp CUDA array by wp.RegisteredGLBuffer: map, device copy, unmap each frame"),
    _buffer("gl-warp-staged", "gl", "staged", "GL buffer <-> Warp array through host memory (pinned on CUDA)"),
    _buffer("gl-cl-sharing", "gl", "sharing", "GL buffer <-> OpenCL buffer by cl_khr_gl_sharing: acquire, "
            "device copy, release"),
    _buffer("gl-cl-staged", "gl", "staged", "GL buffer <-> OpenCL buffer through host memory"),
    _buffer("warp-jax-dlpack", "jax", "dlpack", "Warp array <-> JAX array by DLPack (wp.to_jax / wp.from_jax)"),
    _buffer("warp-jax-staged", "jax", "staged", "Warp array <-> JAX array through a host copy (device_put)"),
    _buffer("warp-numpy-dlpack", "numpy", "dlpack", "Warp array <-> NumPy array by DLPack (np.from_dlpack / "
            "wp.from_dlpack)"),
    _buffer("warp-numpy-staged", "numpy", "staged", "Warp array <-> NumPy array by a copy (wp.copy)"),
    _buffer("warp-cupy-dlpack", "cupy", "dlpack", "Warp array <-> CuPy array by DLPack"),
    _buffer("warp-cupy-staged", "cupy", "staged", "Warp array <-> CuPy array through a host copy"),
    Variant("image-gl-texture", "image pixels -> GL texture -> host -> file (OpenImageIO)", ("pixel",),
            traits=frozenset({"image"})),
    Variant("image-cl-image", "image pixels -> OpenCL image -> host -> file (OpenImageIO)", ("pixel",),
            traits=frozenset({"image"})),
    Variant("image-warp", "image pixels -> Warp array -> host -> file (OpenImageIO)", ("pixel",),
            traits=frozenset({"image"})),
    Variant("particles-gl-vbo", "particles stepped in OpenCL or Warp -> GL vertex buffer -> offscreen frame -> "
            "read back -> PNG", ("strategy", "stage", "frame"), traits=frozenset({"pipeline"})),
]


def peer_of(variant: Variant) -> str:
    return next(p for p in PEERS if variant.has(p))


def mode_of(variant: Variant) -> str:
    return next(m for m in MODES if variant.has(m))


def image_shape(n: int) -> tuple[int, int]:
    """(height, width) of an n-pixel image: 2^ceil(log2(n)/2) wide, whole rows (n = 2^k exactly)."""
    width = 2 ** math.ceil(math.log2(max(n, 1)) / 2)
    return -(-n // width), width


def legs(direction: str) -> int:
    return 2 if direction == "both" else 1


def handoff_data(n: int, rng: np.random.Generator) -> np.ndarray:
    """n float32 values in [-1, 1), the special values at the end where they fit."""
    x = rng.uniform(-1.0, 1.0, n).astype(np.float32)
    if n >= 2 * len(SPECIALS):  # index 0 stays finite: the mutation probe writes there
        x[-len(SPECIALS):] = SPECIALS
        x.view(np.uint32)[-1] = NAN_PAYLOAD
    return x


def image_data(n: int, pixel: str, rng: np.random.Generator) -> np.ndarray:
    h, w = image_shape(n)
    if pixel == "rgba8":
        return rng.integers(0, 256, (h, w, 4), dtype=np.uint8)
    return rng.random((h, w, 4), dtype=np.float32)  # finite: OpenEXR's float keeps all 32 bits


def particle_state(n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """float4 positions inside the box (w = 1) and float4 velocities (w = 0)."""
    pos = np.ones((n, 4), np.float32)
    pos[:, :3] = rng.uniform(-0.9, 0.9, (n, 3))
    vel = np.zeros((n, 4), np.float32)
    vel[:, :3] = rng.uniform(-0.5, 0.5, (n, 3))
    return pos, vel


class LazyInputs(Mapping):
    """The inputs of one n, drawn on first use: a buffer cell needs `x`, an image cell its pixels,
    a pipeline cell its particles. The harness keys inputs by `n` alone (the one axis every variant
    has), so each kind is drawn from its own seed derived from the cell's."""

    def __init__(self, n: int, seed: int):
        self.n, self.seed, self._drawn = n, seed, {}

    def _rng(self, key: str) -> np.random.Generator:
        return np.random.default_rng([self.seed, zlib.crc32(key.encode())])

    def __getitem__(self, key: str):
        if key not in self._drawn:
            if key == "x":
                self._drawn[key] = handoff_data(self.n, self._rng(key))
            elif key in PIXELS:
                self._drawn[key] = image_data(self.n, key, self._rng(key))
            elif key == "particles":
                self._drawn[key] = particle_state(self.n, self._rng(key))
            else:
                raise KeyError(key)
        return self._drawn[key]

    def __iter__(self):
        return iter(("x", *PIXELS, "particles"))

    def __len__(self) -> int:
        return 2 + len(PIXELS)


def bit_equal(got: np.ndarray, want: np.ndarray) -> tuple[bool, int]:
    """(identical bytes and shape, how many elements differ)."""
    got, want = np.ascontiguousarray(got), np.ascontiguousarray(want)
    if got.shape != want.shape or got.dtype != want.dtype:
        return False, int(want.size)
    words = np.uint32 if want.dtype.itemsize == 4 else np.uint8
    return (differ := int(np.count_nonzero(got.view(words) != want.view(words)))) == 0, differ


class Interop(Workload):
    def make_inputs(self, params: dict, rng: np.random.Generator) -> Mapping:
        return LazyInputs(int(params["n"]), int(rng.integers(2**62)))

    def reference(self, params: dict, inputs: Mapping) -> dict:
        return {}  # every check compares with the inputs themselves: a hand-off changes no value

    def check(self, cell: Cell, inputs: Mapping, reference: dict, outputs: dict, context: dict | None = None) -> Check:
        variant = self.variant(cell.variant)
        if variant.has("image"):
            return _check_image(inputs[cell.p["pixel"]], outputs)
        if variant.has("pipeline"):
            return _check_frame(outputs)
        return _check_buffers(inputs["x"], outputs, mode_of(variant))

    def traffic(self, cell: Cell) -> Traffic:
        """The bytes made available at the far side (read once, written once), per leg: zero-copy
        paths move none of them (their own traffic says so), which is the point."""
        p, variant = cell.p, self.variant(cell.variant)
        if variant.has("image"):
            h, w = image_shape(p["n"])
            nbytes = h * w * 4 * np.dtype(PIXELS[p["pixel"]]).itemsize
            return Traffic(2 * nbytes, 2 * nbytes, kind="copy")  # in and back out
        if variant.has("pipeline"):
            return Traffic(16 * p["n"], 16 * p["n"], kind="copy")  # the positions, once
        nbytes = 4 * p["n"] * legs(p["direction"])
        return Traffic(nbytes, nbytes, kind="copy")

    def work(self, cell: Cell) -> Work | None:
        return Work(1, "frame") if self.trait(cell, "pipeline") else None


def _check_buffers(x: np.ndarray, outputs: dict, mode: str) -> Check:
    problems = []
    for leg in ("forward", "back"):
        if leg in outputs:
            ok, differ = bit_equal(outputs[leg], x)
            if not ok:
                problems.append(f"{leg}: {differ} of {x.size} values differ from the input")
    same, seen = outputs.get("same_pointer"), outputs.get("mutation_seen")
    if same is not None:
        if mode == "dlpack" and not (same.all() and seen.all()):
            problems.append(f"DLPack did not share memory (same pointer {same.tolist()}, mutation seen "
                            f"{seen.tolist()})")
        if mode == "staged" and same.any():
            problems.append("the staged copy shares the producer's pointer: nothing was copied")
    detail = "; ".join(problems) or ("bit-equal, zero-copy (same pointer, mutation seen)" if mode == "dlpack"
                                     else "bit-equal")
    return Check(not problems, 0.0 if not problems else math.inf, 0.0, 0.0, detail)


def _check_image(pixels: np.ndarray, outputs: dict) -> Check:
    problems = []
    for where in ("device", "file"):
        ok, differ = bit_equal(outputs[where], pixels)
        if not ok:
            problems.append(f"{where}: {differ} of {pixels.size} channel values differ")
    return Check(not problems, 0.0 if not problems else math.inf, 0.0, 0.0,
                 "; ".join(problems) or "bit-equal on the device and in the file")


def _check_frame(outputs: dict) -> Check:
    from interop.frames import frame_matches

    positions = outputs["positions"]
    problems = []
    ok, differ = bit_equal(outputs["vbo"], positions)
    if not ok:
        problems.append(f"vertex buffer: {differ} of {positions.size} floats differ from the simulation's")
    inside = bool(np.all(np.isfinite(positions)) and np.all(np.abs(positions[:, :3]) <= 1.0))
    if not inside:
        problems.append("positions left the box [-1, 1]^3")
    drawn, detail = frame_matches(outputs["frame"], positions)
    if not drawn:
        problems.append(f"frame: {detail}")
    return Check(not problems, 0.0 if not problems else math.inf, 0.0, 0.0,
                 "; ".join(problems) or f"vertex buffer bit-equal; PNG {detail}")


WORKLOAD = Interop(
    "interop",
    "hand-offs between the APIs (GL, OpenCL, Warp, JAX, NumPy, CuPy, OpenImageIO), each beside its staged copy",
    AXES,
    problem_axes=("n",),
    variants=VARIANTS,
    input_axes=("n",),
    readout=Readout(pivots=("direction", "stage"), table_pivot="stage"),
    order=90,
)
