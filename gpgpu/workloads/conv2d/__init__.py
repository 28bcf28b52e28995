"""`conv2d`: general 2-D convolution of a single-channel float32 image with a k x k mask (k odd,
r = k // 2), clamp-to-edge boundary. Computed as a correlation (no mask flip), which is what
scipy.ndimage.correlate and cv2.filter2D compute:

    out[y, x] = sum_{j, i < k} mask[j, i] * image[clamp(y + j - r), clamp(x + i - r)]

Masks: box3 / box5 (normalised, 1/k^2), sobel-x = [[-1, 0, 1], [-2, 0, 2], [-1, 0, 1]], sobel-y
its transpose, random5 a 5 x 5 uniform(-1, 1) mask drawn from the cell's seeded rng. Every
backend gets the same float32 mask; the float64 reference uses that float32 mask (widened), so
the check measures the arithmetic of the variant, not the rounding of 1/9.

data=normal: standard-normal image. data=integer: image integers 0..15 and integer masks (box:
all ones; Sobel as is; random5: integers -3..3). Every partial sum is then an integer of
magnitude <= 15 * sum|mask| <= 15 * 75 < 2^24, exact in float32 in any order of summation, so
the result must equal the reference exactly.

Tolerance (normal data): one output is a sum of n = k^2 products. In float32 (unit roundoff
u = 2^-24), whatever the order of the additions (one chain, a tree, SIMD lanes, FMA contraction,
a library's own blocking), the error is at most gamma_n * sum |mask[j, i]| * |image[...]| with
gamma_n = n u / (1 - n u) (Higham, Accuracy and Stability of Numerical Algorithms, 3.1 and 3.5),
and the final rounding to float32 is inside that bound. Bounding the image by its maximum:

    |out - ref| <= gamma_n * max|image| * sum|mask| <= (k^2 + 4) * 2^-24 * max|image| * sum|mask|

(n u < 2^-19 here, so gamma_n < (n + 4) u with room to spare). Libraries that accumulate in
float64 (scipy.ndimage) land well inside it. Interior pixels and the border band (width r, where
clamping bugs show) are checked separately and reported apart.
"""

from __future__ import annotations

import math

import numpy as np

from gpgpu.workloads.axes import Axis
from gpgpu.workloads.common import group_axis, host_memory_axis
from gpgpu.workloads.spec import Cell, Check, Readout, Traffic, Variant, Workload

GROUPS = ("8x8", "16x16", "32x8", "64x4", "256x1", "16x8", "32x4", "32x32")
MASKS = ("box3", "box5", "sobel-x", "sobel-y", "random5")
MASK_SIDE = {"box3": 3, "box5": 5, "sobel-x": 3, "sobel-y": 3, "random5": 5}
MASK_MEMORY = ("constant", "global", "compile-time")
SOBEL_X = np.array([[-1, 0, 1], [-2, 0, 2], [-1, 0, 1]], dtype=np.float64)

AXES = [
    Axis("size", "count", (1024,), minimum=1, maximum=2**13, help="image side in pixels (square, any side >= 1)"),
    Axis("mask", "str", ("sobel-x",), choices=MASKS,
         help="box3 / box5 (1/k^2), sobel-x / sobel-y (3 x 3), random5 (seeded uniform(-1, 1) 5 x 5)"),
    Axis("data", "str", ("normal",), choices=("normal", "integer"), role="data",
         help="normal: standard-normal image; integer: image 0..15 and an integer mask (exact)"),
    host_memory_axis(),
    group_axis(shapes=GROUPS),
    Axis("mask_memory", "str", ("constant",), choices=MASK_MEMORY, role="memory",
         help="where the mask lives: constant memory / UBO / by-value, a global buffer, or compile-time constants"),
]

LAUNCH_AXES = ("group", "mask_memory")

VARIANTS = [
    Variant("direct", "k x k taps straight from global memory, indices clamped", LAUNCH_AXES),
    Variant("local-tile", "the group's tile plus an r-wide apron on all sides staged in local/shared "
            "memory, then k x k taps from there", LAUNCH_AXES, traits=frozenset({"local"})),
    Variant("image", "k x k taps through the texture unit (image2d_t / sampler2D / Texture2D), "
            "clamp-to-edge addressing, nearest filtering", LAUNCH_AXES, traits=frozenset({"image"})),
    Variant("library", "the library call: NumPy float32 shifted sums over an edge-padded image, "
            "scipy.ndimage.correlate, cv2.filter2D, jax correlate", baseline=True),
]


def mask_side(cell_or_params) -> int:
    params = cell_or_params.p if isinstance(cell_or_params, Cell) else cell_or_params
    return MASK_SIDE[params["mask"]]


def make_mask(name: str, integer: bool, rng: np.random.Generator) -> np.ndarray:
    """The k x k mask as float64 values that float32 holds exactly or rounds once."""
    k = MASK_SIDE[name]
    if name.startswith("box"):
        return np.ones((k, k)) if integer else np.full((k, k), 1.0 / (k * k))
    if name == "sobel-x":
        return SOBEL_X.copy()
    if name == "sobel-y":
        return SOBEL_X.T.copy()
    if integer:
        return rng.integers(-3, 4, (k, k)).astype(np.float64)
    return rng.uniform(-1.0, 1.0, (k, k))


def correlate_reference(image: np.ndarray, mask: np.ndarray, band: int = 32) -> np.ndarray:
    """float64 correlation over the edge-padded image (clamp to edge), one shifted multiply-add
    per tap. Bands of rows keep the working arrays in cache (8192^2 x 25 taps: 5 s instead of
    18); every pixel still adds its taps in the same order, so the result is the same."""
    k = mask.shape[0]
    r = k // 2
    h, w = image.shape
    padded = np.pad(image.astype(np.float64), r, mode="edge")
    out = np.zeros((h, w))
    scratch = np.empty((band, w))
    for y0 in range(0, h, band):
        rows = out[y0:y0 + band]
        product = scratch[:rows.shape[0]]
        for j in range(k):
            for i in range(k):
                np.multiply(padded[y0 + j:y0 + j + rows.shape[0], i:i + w], mask[j, i], out=product)
                rows += product
    return out


def tolerance(image: np.ndarray, mask: np.ndarray) -> float:
    """The float32 bound of the module docstring: (k^2 + 4) u max|image| sum|mask|."""
    n = mask.size
    return (n + 4) * 2.0**-24 * float(np.abs(image).max()) * float(np.abs(mask.astype(np.float64)).sum())



class Conv2d(Workload):
    def make_inputs(self, params: dict, rng: np.random.Generator) -> dict[str, np.ndarray]:
        side, integer = params["size"], params["data"] == "integer"
        if integer:
            image = rng.integers(0, 16, (side, side)).astype(np.float32)
        else:
            image = rng.standard_normal((side, side), dtype=np.float32)
        mask = make_mask(params["mask"], integer, rng).astype(np.float32)
        return {"image": image, "mask": mask, "mask64": mask.astype(np.float64)}

    def reference(self, params: dict, inputs: dict) -> dict:
        return {"image": correlate_reference(inputs["image"], inputs["mask64"])}

    def check(self, cell: Cell, inputs: dict, reference: dict, outputs: dict,
              context: dict | None = None) -> Check:
        stored = np.asarray(outputs["image"])
        want = reference["image"]
        if stored.dtype != np.float32:
            return Check(False, math.inf, math.inf, 0.0, f"stored as {stored.dtype}, want float32")
        if stored.shape != want.shape:
            return Check(False, math.inf, math.inf, 0.0, f"shape {stored.shape}, want {want.shape}")
        got = stored.astype(np.float64)
        if not np.all(np.isfinite(got)):
            return Check(False, math.inf, math.inf, 0.0, f"{int(np.sum(~np.isfinite(got)))} non-finite pixels")
        inner, border = split_errors(np.abs(got - want), mask_side(cell) // 2)
        max_err = max(inner, border)
        rel = float(np.sqrt(((got - want) ** 2).sum() / max((want ** 2).sum(), 1e-300)))
        if cell.p["data"] == "integer":
            return Check(max_err == 0, max_err, rel, 0.0, f"exact: interior {inner:g}, border {border:g}")
        tol = tolerance(inputs["image"], inputs["mask"])
        return Check(max_err <= tol, max_err, rel, tol, f"interior {inner:.3g}, border {border:.3g} "
                                                        f"(tolerance {tol:.3g})")

    def traffic(self, cell: Cell) -> Traffic:
        """Compulsory traffic: the image read once and written once; 2 k^2 flops per pixel."""
        pixels = cell.p["size"] ** 2
        return Traffic(bytes_read=4 * pixels, bytes_written=4 * pixels,
                       flops=2 * mask_side(cell) ** 2 * pixels, kind="copy")


def split_errors(err: np.ndarray, r: int) -> tuple[float, float]:
    """Largest error of the interior and of the border band of width r (where clamping acts)."""
    if err.shape[0] <= 2 * r or err.shape[1] <= 2 * r:
        return 0.0, float(err.max())
    interior = err[r:-r, r:-r]
    band = err.copy()
    band[r:-r, r:-r] = 0
    return float(interior.max()), float(band.max())


def own_traffic(cell: Cell, gx: int, gy: int) -> Traffic:
    """The variant's own model: local-tile reads every tile with its apron from global memory
    (neighbouring tiles' aprons overlap); direct and image reuse taps through caches, not counted."""
    compulsory = WORKLOAD.traffic(cell)
    if cell.variant != "local-tile":
        return compulsory
    side, r = cell.p["size"], mask_side(cell) // 2
    tiles = math.ceil(side / gx) * math.ceil(side / gy)
    read = 4 * tiles * (gx + 2 * r) * (gy + 2 * r)
    return Traffic(read, compulsory.bytes_written, compulsory.flops, kind="copy")


WORKLOAD = Conv2d(
    "conv2d",
    "general 2-D convolution (correlation) with a k x k mask, clamp-to-edge, float32 single channel",
    AXES,
    problem_axes=("size", "mask", "data", "host_memory"),
    variants=VARIANTS,
    input_axes=("size", "mask", "data"),
    readout=Readout(pivots=("mask", "mask_memory"), table_pivot="mask"),
    order=40,
)
