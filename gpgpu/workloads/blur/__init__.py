"""`blur`: separable Gaussian blur, clamp-to-edge boundary, of single-channel float32 (`pixel=r32f`)
or interleaved RGBA images stored as float32 (`rgba32f`) or uint8 (`rgba8`).

RGBA: every channel, alpha included, is blurred as stored (no colour-space conversion, no
premultiplication) and written back in its storage type; uint8 results are rounded to nearest and
saturated, and pass within 1 LSB of the float64 reference (each API rounds its own way).

Weights: radius r (1..32), sigma = r / 3, w_k = exp(-k^2 / (2 sigma^2)) normalised in float64.
The `data=integer` case uses integer images (0..15) and integer triangle weights (r + 1 - |k|),
so every order of summation gives the same exact result. Tolerance otherwise: the longest chain
of taps a variant adds into one output, (taps + 4) * 2^-24 * max|image|, checked separately on
interior pixels and on the border band (width r), where clamping bugs show.
"""

from __future__ import annotations

import math

import numpy as np

from gpgpu.errors import Skip
from gpgpu.workloads.axes import Axis
from gpgpu.workloads.common import group_axis, host_memory_axis
from gpgpu.workloads.spec import Cell, Check, Readout, Traffic, Variant, Workload

WEIGHT_SPACES = ("constant", "global", "compile-time")
PIXELS = ("r32f", "rgba32f", "rgba8")
CHANNELS = {"r32f": 1, "rgba32f": 4, "rgba8": 4}
STORED_BYTES = {"r32f": 4, "rgba32f": 16, "rgba8": 4}  # per pixel
UINT8_TOLERANCE = 1.0  # 1 LSB: rounding of the last step differs per API

AXES = [
    Axis("size", "count", (1024,), minimum=1, maximum=2**13, help="image side in pixels (square, any side >= 1)"),
    Axis("radius", "int", (8,), minimum=1, maximum=32, help="taps per pass = 2 radius + 1; sigma = radius / 3"),
    Axis("data", "str", ("normal",), choices=("normal", "integer"), role="data",
         help="normal: uniform [0, 1) image, Gaussian weights; integer: exact integer image and weights"),
    Axis("input", "file", ("random",), choices=("random",), role="data",
         help="random, or an image file (first channel, centre-cropped or edge-padded to size)"),
    Axis("pixel", "str", ("r32f",), choices=PIXELS, role="memory",
         help="storage: r32f single-channel float32, rgba32f / rgba8 interleaved RGBA float32 / uint8"),
    host_memory_axis(),
    group_axis(),
    Axis("weights", "str", ("constant",), choices=WEIGHT_SPACES, role="memory",
         help="where the weights live: constant memory / UBO, a global buffer, or compile-time constants"),
    Axis("items_per_thread", "int", (1,), minimum=1, maximum=16, role="launch",
         help="consecutive output pixels along x each work-item writes (the group covers width x items)"),
    Axis("strip_rows", "int", (64,), minimum=1, maximum=2**13, role="launch",
         help="sliding-private: output rows each work-item walks down"),
    Axis("row_loads", "str", ("shared",), choices=("shared", "per-tap"), role="memory",
         help="sliding-private's row blurs: shared: a work-item's items_per_thread outputs share one load of "
              "their 2r + items input pixels into registers; per-tap: every output loads its own 2r + 1 taps "
              "(OpenCL: one vector load of the items' taps at a time)"),
]

LAUNCH_AXES = ("group", "weights", "items_per_thread")

VARIANTS = [
    Variant("direct-2d", "(2r+1)^2 taps straight from global memory", LAUNCH_AXES,
            traits=frozenset({"single-pass"})),
    Variant("separable-global", "row pass then column pass, intermediate image in global memory",
            LAUNCH_AXES),
    Variant("separable-local", "each pass loads a tile plus its apron into local/shared memory",
            LAUNCH_AXES, traits=frozenset({"local"})),
    Variant("fused-local", "one kernel: tile plus apron on all sides in local memory, row pass into "
            "a second local array, then the column pass; no intermediate image", LAUNCH_AXES,
            traits=frozenset({"local", "single-pass"})),
    Variant("sliding-private", "one kernel, no intermediate image, no local memory: each work-item walks "
            "down a strip of strip_rows rows keeping the last 2r+1 row-blurred values in private memory "
            "(registers)", LAUNCH_AXES + ("strip_rows", "row_loads"), traits=frozenset({"single-pass"})),
    Variant("image", "both passes read through the texture unit (image2d_t / sampler2D / Texture2D), "
            "clamp-to-edge sampling", LAUNCH_AXES, traits=frozenset({"image"})),
    # hardware bilinear filtering keeps 8 fractional bits of the sample position
    Variant("linear-sampling", "image passes with pairs of taps merged into one bilinear fetch "
            "(half the fetches; tolerance 1e-3 of the image range: GPUs filter with 8-bit fractions)",
            LAUNCH_AXES, traits=frozenset({"image", "linear"}), tolerance=1e-3),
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


REFERENCE_STRIP = 256  # rows the float64 reference works on at a time: its temporaries stay small


def separable_reference(image: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """float64 row pass then column pass on an edge-padded image (clamp to edge), the taps added in
    order k = 0..2r; an RGBA image (height, width, 4) is blurred channel by channel. Works a strip
    of rows at a time, so beside its float64 result it holds one float64 copy of the image and a
    strip's worth of temporaries."""
    if image.ndim == 3:
        out = np.empty(image.shape, np.float64)
        for c in range(image.shape[2]):
            out[:, :, c] = separable_reference(image[:, :, c], weights)
        return out
    r = len(weights) // 2
    h, w = image.shape
    rows = np.empty((h, w), np.float64)
    for start in range(0, h, REFERENCE_STRIP):
        padded = np.pad(image[start:start + REFERENCE_STRIP].astype(np.float64), ((0, 0), (r, r)), mode="edge")
        _taps_into(rows[start:start + REFERENCE_STRIP], weights, lambda k, n: padded[:, k:k + w])
    out = np.empty((h, w), np.float64)
    for start in range(0, h, REFERENCE_STRIP):
        stop = min(start + REFERENCE_STRIP, h)
        block = rows[np.clip(np.arange(start - r, stop + r), 0, h - 1)]  # clamped rows around the strip
        _taps_into(out[start:stop], weights, lambda k, n: block[k:k + n])
    return out


def _taps_into(target: np.ndarray, weights: np.ndarray, shifted) -> None:
    """target = sum over k of weights[k] * shifted(k), added in order (as sum() would)."""
    target[...] = 0.0
    product = np.empty_like(target)
    for k, wk in enumerate(weights):
        np.multiply(shifted(k, target.shape[0]), wk, out=product)
        target += product


def image_from_file(path: str, side: int, integer: bool, pixel: str = "r32f") -> np.ndarray:
    """The file's stored values (no colour conversion), centre-cropped or edge-padded to
    side x side: its first channel for r32f, RGBA for the others (grey replicated, a missing
    alpha opaque); rgba8 as 0..255 integers, the exact integer case quantised to 0..15."""
    from gpgpu.workloads import imageio

    pixels = imageio.read(path).pixels
    rows = _fit(pixels.shape[0], side)
    cols = _fit(pixels.shape[1], side)
    pad = ((0, max(0, side - pixels.shape[0])), (0, max(0, side - pixels.shape[1])), (0, 0))
    fitted = np.pad(pixels[rows[0]:rows[1], cols[0]:cols[1]], pad, mode="edge")
    fitted = fitted[:, :, 0] if pixel == "r32f" else as_rgba(fitted)
    if integer:
        fitted = np.round(fitted * 15)
    if pixel == "rgba8":
        return np.ascontiguousarray(np.clip(np.round(fitted * 255), 0, 255), dtype=np.uint8)
    return np.ascontiguousarray(fitted, dtype=np.float32)


def as_rgba(pixels: np.ndarray) -> np.ndarray:
    """(h, w, c) -> (h, w, 4): grey replicated to RGB, an absent alpha set to 1."""
    c = pixels.shape[2]
    rgb = np.repeat(pixels[:, :, :1], 3, axis=2) if c < 3 else pixels[:, :, :3]
    alpha = pixels[:, :, 3:4] if c >= 4 else (pixels[:, :, 1:2] if c == 2 else np.ones_like(pixels[:, :, :1]))
    return np.concatenate([rgb, alpha], axis=2)


def _fit(length: int, side: int) -> tuple[int, int]:
    start = max(0, (length - side) // 2)
    return start, start + min(length, side)



class Blur(Workload):
    def make_inputs(self, params: dict, rng: np.random.Generator) -> dict[str, np.ndarray]:
        side, r, pixel = params["size"], params["radius"], params.get("pixel", "r32f")
        shape = (side, side) if pixel == "r32f" else (side, side, 4)
        if params["data"] == "integer":
            if 15 * (r + 1) ** 4 >= 2**24:
                raise Skip(f"integer-exact blur needs 15 (r+1)^4 < 2^24; radius {r} is too large")
            if pixel == "rgba8":
                raise Skip("data=integer uses unnormalised weights whose sums overflow uint8 storage; "
                           "use pixel=r32f or rgba32f")
            image = rng.integers(0, 16, shape).astype(np.float32)
            weights = integer_weights(r)
        else:
            image = rng.random(shape, dtype=np.float32)
            weights = gaussian_weights(r)
        if params.get("input", "random") != "random":
            image = image_from_file(params["input"], side, integer=params["data"] == "integer", pixel=pixel)
        elif pixel == "rgba8":
            image = rng.integers(0, 256, shape).astype(np.uint8)
        return {"image": image, "weights": weights.astype(np.float32), "weights64": weights}

    def reference(self, params: dict, inputs: dict) -> dict:
        return {"image": separable_reference(inputs["image"], inputs["weights64"])}

    def check(self, cell: Cell, inputs: dict, reference: dict, outputs: dict,
              context: dict | None = None) -> Check:
        stored = np.asarray(outputs["image"])
        want = reference["image"]
        if stored.dtype != inputs["image"].dtype:
            return Check(False, math.inf, math.inf, 0.0, f"stored as {stored.dtype}, want {inputs['image'].dtype}")
        if stored.shape != want.shape:
            return Check(False, math.inf, math.inf, 0.0, f"shape {stored.shape}, want {want.shape}")
        errors = _region_errors(stored, want, cell.p["radius"])
        if errors is None:
            return Check(False, math.inf, math.inf, 0.0, f"{int(np.sum(~np.isfinite(stored)))} non-finite pixels")
        inner_max, border_max, rel = errors
        max_err = max(inner_max, border_max)
        if cell.p["data"] == "integer":
            ok = max_err == 0
            return Check(ok, max_err, rel, 0.0, f"exact: interior {inner_max:g}, border {border_max:g}")
        if cell.p.get("pixel") == "rgba8":
            ok = max_err <= UINT8_TOLERANCE
            return Check(ok, max_err, rel, UINT8_TOLERANCE, f"uint8 within 1 LSB: interior {inner_max:.3g}, "
                                                            f"border {border_max:.3g}")
        taps = (context or {}).get("serial_chain", serial_chain(cell))
        scale = float(np.abs(inputs["image"]).max())
        tol = max((taps + 4) * 2.0**-24 * scale, self.variant(cell.variant).tolerance * scale)
        ok = max_err <= tol
        return Check(ok, max_err, rel, tol, f"interior {inner_max:.3g}, border {border_max:.3g}")

    def check_in_strips(self, cell: Cell, image: np.ndarray, weights64: np.ndarray, got: np.ndarray,
                        context: dict | None = None, strip_rows: int = 512) -> Check:
        """This check on a large single-channel image a strip of rows at a time (`gpgpu blur` on
        a photograph): each strip's reference is blurred from the input rows it needs, so memory
        stays a few strips, not float64 copies of the image. A strip's first and last rows count
        as its border band; the verdict, one tolerance over both, is the whole image's."""
        r, h = cell.p["radius"], image.shape[0]
        worst: Check | None = None
        for start in range(0, h, strip_rows):
            stop = min(start + strip_rows, h)
            # the input rows the strip needs, clamped at the image's edges as the blur clamps
            rows = np.clip(np.arange(start - r, stop + r), 0, h - 1)
            want = separable_reference(image[rows], weights64)[r: r + stop - start]
            part = self.check(cell, {"image": image[start:stop], "weights64": weights64}, {"image": want},
                              {"image": got[start:stop]}, context)
            if not part.ok:
                return Check(False, part.max_abs_err, part.rel_err, part.tolerance,
                             f"rows {start}..{stop - 1}: {part.detail}")
            if worst is None or part.max_abs_err / (part.tolerance or 1) > worst.max_abs_err / (worst.tolerance or 1):
                worst = part
        return worst or Check(True, 0.0, 0.0, 0.0, "empty image")

    def pictures(self, verified: list[dict]) -> list:
        from gpgpu.workloads.blur.pictures import pictures

        return pictures(verified)

    def traffic(self, cell: Cell) -> Traffic:
        """Compulsory traffic: the image read once and written once, in its storage type."""
        pixel = cell.p.get("pixel", "r32f")
        pixels = cell.p["size"] ** 2
        taps = 2 * cell.p["radius"] + 1
        flops = 2 * taps * taps * pixels if cell.variant == "direct-2d" else 4 * taps * pixels
        flops *= CHANNELS[pixel]
        stored = STORED_BYTES[pixel] * pixels
        return Traffic(bytes_read=stored, bytes_written=stored, flops=flops, kind="copy")


def _region_errors(stored: np.ndarray, want: np.ndarray, r: int, rows: int = 256) -> tuple[float, float, float] | None:
    """(interior max, border-band max, relative L2) of |stored - want|, a strip of rows at a time
    (no float64 copy of the whole output); None when a pixel is not finite."""
    h, w = want.shape[:2]
    inner = border = squares = norm = 0.0
    for start in range(0, h, rows):
        got = stored[start:start + rows].astype(np.float64)
        if not np.all(np.isfinite(got)):
            return None
        ref = want[start:start + rows]
        err = np.abs(got - ref)
        ys = np.arange(start, start + err.shape[0])
        band_rows = (ys < r) | (ys >= h - r)
        if w > 2 * r:
            middle = err[~band_rows][:, r:w - r]
            if middle.size:
                inner = max(inner, float(middle.max()))
            edges = np.concatenate([err[:, :r].reshape(-1), err[:, w - r:].reshape(-1), err[band_rows].reshape(-1)])
        else:
            edges = err.reshape(-1)
        if edges.size:
            border = max(border, float(edges.max()))
        squares += float((err ** 2).sum())
        norm += float((ref ** 2).sum())
    return inner, border, math.sqrt(squares / max(norm, 1e-300))


def own_traffic(cell: Cell) -> Traffic:
    """The variant's own model: separable passes also write and re-read a float32 intermediate."""
    compulsory = WORKLOAD.traffic(cell)
    if cell.variant in ("direct-2d", "fused-local"):
        return compulsory  # tile overlap is re-read through caches, not counted
    if cell.variant == "sliding-private":  # each strip also reads the 2r input rows around it
        strip = min(cell.p["strip_rows"], cell.p["size"])
        reread = compulsory.bytes_read * (strip + 2 * cell.p["radius"]) // strip
        return Traffic(reread, compulsory.bytes_written, compulsory.flops, kind="copy")
    middle = 4 * CHANNELS[cell.p.get("pixel", "r32f")] * cell.p["size"] ** 2
    return Traffic(compulsory.bytes_read + middle, compulsory.bytes_written + middle, compulsory.flops, kind="copy")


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
    "separable Gaussian blur, clamp-to-edge, float32 single channel or RGBA float32 / uint8",
    AXES,
    problem_axes=("size", "radius", "data", "input", "pixel", "host_memory"),
    variants=VARIANTS,
    input_axes=("size", "radius", "data", "input", "pixel"),
    readout=Readout(pivots=("radius", "weights", "pixel", "items_per_thread"), table_pivot="radius"),
    order=30,
)
