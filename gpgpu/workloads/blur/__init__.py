"""`blur`: separable Gaussian blur of single-channel float32 images, clamp-to-edge boundary.

Weights: radius r (1..32), sigma = r / 3, w_k = exp(-k^2 / (2 sigma^2)) normalised in float64.
The `data=integer` case uses integer images (0..15) and integer triangle weights (r + 1 - |k|),
so every order of summation gives the same exact result. Tolerance otherwise: the longest chain
of taps a variant adds into one output, (taps + 4) * 2^-24 * max|image|, checked separately on
interior pixels and on the border band (width r), where clamping bugs show.
"""

from __future__ import annotations

import math

import numpy as np

from gpgpu.axes import Axis
from gpgpu.backends.base import HOST_MEMORY_STRATEGIES
from gpgpu.errors import Skip
from gpgpu.workloads.spec import Cell, Check, Traffic, Variant, Workload

GROUPS = ("8x8", "16x16", "32x8", "64x4", "256x1", "16x8", "32x4", "32x32")
WEIGHT_SPACES = ("constant", "global", "compile-time")

AXES = [
    Axis("size", "pow2", (1024,), minimum=2**6, maximum=2**13, help="image side in pixels (square)"),
    Axis("radius", "int", (8,), minimum=1, maximum=32, help="taps per pass = 2 radius + 1; sigma = radius / 3"),
    Axis("data", "str", ("normal",), choices=("normal", "integer"),
         help="normal: uniform [0, 1) image, Gaussian weights; integer: exact integer image and weights"),
    Axis("input", "file", ("random",), choices=("random",),
         help="random, or an image file (first channel, centre-cropped or edge-padded to size)"),
    Axis("host_memory", "str", ("copy",), choices=HOST_MEMORY_STRATEGIES),
    Axis("group", "str", ("16x16",), choices=GROUPS, help="work-group shape, width x height"),
    Axis("weights", "str", ("constant",), choices=WEIGHT_SPACES,
         help="where the weights live: constant memory / UBO, a global buffer, or compile-time constants"),
]

VARIANTS = [
    Variant("direct-2d", "(2r+1)^2 taps straight from global memory", ("group", "weights")),
    Variant("separable-global", "row pass then column pass, intermediate image in global memory",
            ("group", "weights")),
    Variant("separable-local", "each pass loads a tile plus its apron into local/shared memory",
            ("group", "weights")),
    Variant("fused-local", "one kernel: tile plus apron on all sides in local memory, row pass into "
            "a second local array, then the column pass; no intermediate image", ("group", "weights")),
    Variant("image", "both passes read through the texture unit (image2d_t / sampler2D / Texture2D), "
            "clamp-to-edge sampling", ("group", "weights")),
    Variant("linear-sampling", "image passes with pairs of taps merged into one bilinear fetch "
            "(half the fetches; tolerance 1e-3 of the image range: GPUs filter with 8-bit fractions)",
            ("group", "weights")),
    Variant("library", "the library call: NumPy float32 separable passes, jax (edge-padded input, "
            "'valid' convolution)", baseline=True),
]


def gaussian_weights(radius: int) -> np.ndarray:
    sigma = radius / 3.0
    k = np.arange(-radius, radius + 1, dtype=np.float64)
    w = np.exp(-0.5 * (k / sigma) ** 2)
    return w / w.sum()


def integer_weights(radius: int) -> np.ndarray:
    k = np.arange(-radius, radius + 1)
    return (radius + 1 - np.abs(k)).astype(np.float64)


def separable_reference(image: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """float64 row pass then column pass on an edge-padded image (clamp to edge)."""
    r = len(weights) // 2
    h, w = image.shape
    padded = np.pad(image.astype(np.float64), ((0, 0), (r, r)), mode="edge")
    rows = sum(weights[k] * padded[:, k:k + w] for k in range(2 * r + 1))
    padded = np.pad(rows, ((r, r), (0, 0)), mode="edge")
    return sum(weights[k] * padded[k:k + h, :] for k in range(2 * r + 1))


def image_from_file(path: str, side: int, integer: bool) -> np.ndarray:
    """The file's first channel as stored values (no colour conversion), centre-cropped or
    edge-padded to side x side; for the exact integer case quantised to 0..15."""
    from gpgpu import imageio

    channel = imageio.read(path).pixels[:, :, 0]
    rows = _fit(channel.shape[0], side)
    cols = _fit(channel.shape[1], side)
    fitted = np.pad(channel[rows[0]:rows[1], cols[0]:cols[1]],
                    ((0, max(0, side - channel.shape[0])), (0, max(0, side - channel.shape[1]))), mode="edge")
    if integer:
        fitted = np.round(fitted * 15)
    return np.ascontiguousarray(fitted, dtype=np.float32)


def _fit(length: int, side: int) -> tuple[int, int]:
    start = max(0, (length - side) // 2)
    return start, start + min(length, side)


def parse_group(text: str) -> tuple[int, int]:
    gx, gy = text.split("x")
    return int(gx), int(gy)


class Blur(Workload):
    def make_inputs(self, params: dict, rng: np.random.Generator) -> dict[str, np.ndarray]:
        side, r = params["size"], params["radius"]
        if params["data"] == "integer":
            if 15 * (r + 1) ** 4 >= 2**24:
                raise Skip(f"integer-exact blur needs 15 (r+1)^4 < 2^24; radius {r} is too large")
            image = rng.integers(0, 16, (side, side)).astype(np.float32)
            weights = integer_weights(r)
        else:
            image = rng.random((side, side), dtype=np.float32)
            weights = gaussian_weights(r)
        if params.get("input", "random") != "random":
            image = image_from_file(params["input"], side, integer=params["data"] == "integer")
        return {"image": image, "weights": weights.astype(np.float32), "weights64": weights}

    def reference(self, params: dict, inputs: dict) -> dict:
        return {"image": separable_reference(inputs["image"], inputs["weights64"])}

    def check(self, cell: Cell, inputs: dict, reference: dict, outputs: dict,
              launch_shape: dict | None = None) -> Check:
        got = np.asarray(outputs["image"], dtype=np.float64)
        want = reference["image"]
        if got.shape != want.shape:
            return Check(False, math.inf, math.inf, 0.0, f"shape {got.shape}, want {want.shape}")
        if not np.all(np.isfinite(got)):
            return Check(False, math.inf, math.inf, 0.0, f"{int(np.sum(~np.isfinite(got)))} non-finite pixels")
        err = np.abs(got - want)
        r = cell.p["radius"]
        interior = err[r:-r, r:-r] if err.shape[0] > 2 * r else err[:0, :0]
        border = err.copy()
        if interior.size:
            border[r:-r, r:-r] = 0
        inner_max = float(interior.max()) if interior.size else 0.0
        border_max = float(border.max())
        max_err = max(inner_max, border_max)
        rel = float(np.sqrt((err ** 2).sum() / max((want ** 2).sum(), 1e-300)))
        if cell.p["data"] == "integer":
            ok = max_err == 0
            return Check(ok, max_err, rel, 0.0, f"exact: interior {inner_max:g}, border {border_max:g}")
        taps = (launch_shape or {}).get("serial_chain", 2 * (2 * r + 1))
        tol = (taps + 4) * 2.0**-24 * float(np.abs(inputs["image"]).max())
        # hardware bilinear filtering keeps 8 fractional bits of the tap position
        tol = max(tol, (launch_shape or {}).get("filter_tolerance", 0.0) * float(np.abs(inputs["image"]).max()))
        ok = max_err <= tol
        return Check(ok, max_err, rel, tol, f"interior {inner_max:.3g}, border {border_max:.3g}")

    def traffic(self, cell: Cell) -> Traffic:
        pixels = cell.p["size"] ** 2
        taps = 2 * cell.p["radius"] + 1
        flops = 2 * taps * taps * pixels if cell.variant == "direct-2d" else 4 * taps * pixels
        return Traffic(bytes_read=4 * pixels, bytes_written=4 * pixels, flops=flops, kind="copy")


def own_traffic(cell: Cell) -> Traffic:
    """The variant's own model: separable passes move the intermediate image out and back."""
    pixels = cell.p["size"] ** 2
    compulsory = WORKLOAD.traffic(cell)
    if cell.variant in ("direct-2d", "fused-local"):
        return compulsory  # tile overlap is re-read through caches, not counted
    return Traffic(8 * pixels, 8 * pixels, compulsory.flops, kind="copy")


def merged_taps(weights: np.ndarray) -> np.ndarray:
    """(offset, weight) pairs of the linear-sampling trick: the centre tap alone, then taps
    k and k+1 on each side merged at offset k + w[k+1] / (w[k] + w[k+1]) with weight w[k] + w[k+1]."""
    r = len(weights) // 2
    right = []
    k = 1
    while k <= r:
        if k + 1 <= r:
            w1, w2 = weights[r + k], weights[r + k + 1]
            right.append((k + w2 / (w1 + w2), w1 + w2))
            k += 2
        else:
            right.append((float(k), weights[r + k]))
            k += 1
    taps = [(-o, w) for o, w in reversed(right)] + [(0.0, weights[r])] + right
    return np.asarray(taps, dtype=np.float64)


def serial_chain(cell: Cell) -> int:
    taps = 2 * cell.p["radius"] + 1
    if cell.variant == "linear-sampling":
        return 2 * len(merged_taps(np.ones(taps))) + 4  # each bilinear fetch adds two products
    return taps * taps if cell.variant == "direct-2d" else 2 * taps


WORKLOAD = Blur(
    "blur",
    "separable Gaussian blur, clamp-to-edge, float32 single channel",
    AXES,
    problem_axes=("size", "radius", "data", "input", "host_memory"),
    variants=VARIANTS,
    input_axes=("size", "radius", "data", "input"),
)
