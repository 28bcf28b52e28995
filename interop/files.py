"""Pixels to and from image files through OpenImageIO, bit-exact: (height, width, channels) uint8
(PNG) or float32 (OpenEXR, 32-bit float channels), RGBA with alpha in channel 3.

OpenImageIO associates (premultiplies) a PNG's alpha on read and divides it out on write unless
both the reader's configuration and the writer's spec say `oiio:UnassociatedAlpha`: without them a
round trip changes every pixel whose alpha is below 255."""

from __future__ import annotations

from pathlib import Path

import numpy as np

FORMATS = {np.dtype(np.uint8): "uint8", np.dtype(np.float32): "float"}
SUFFIX = {np.dtype(np.uint8): ".png", np.dtype(np.float32): ".exr"}
CHANNELS = ("R", "G", "B", "A")


MISSING = "OpenImageIO is not installed (pip install 'gpgpu-bench[image]')"


def missing() -> str | None:
    """Why files cannot be written here (OpenImageIO absent), or None."""
    try:
        import OpenImageIO  # noqa: F401
    except ImportError:
        return MISSING
    return None


def _oiio():
    try:
        import OpenImageIO as oiio
    except ImportError:
        raise RuntimeError(MISSING) from None
    return oiio


def suffix_for(dtype) -> str:
    return SUFFIX[np.dtype(dtype)]


def write_pixels(path: str | Path, pixels: np.ndarray) -> None:
    oiio = _oiio()
    h, w, c = pixels.shape
    spec = oiio.ImageSpec(w, h, c, FORMATS[pixels.dtype])
    spec.channelnames = CHANNELS[:c]
    spec.alpha_channel = 3 if c == 4 else -1
    spec.attribute("oiio:UnassociatedAlpha", 1)
    target = oiio.ImageOutput.create(str(path))
    if target is None or not target.open(str(path), spec):
        raise RuntimeError(f"cannot write {path}: {oiio.geterror()}")
    try:
        if not target.write_image(np.ascontiguousarray(pixels)):
            raise RuntimeError(f"cannot write {path}: {target.geterror()}")
    finally:
        target.close()


def read_pixels(path: str | Path, dtype) -> np.ndarray:
    """The file's pixels as `dtype` (its stored type: no conversion for a file written here)."""
    oiio = _oiio()
    config = oiio.ImageSpec()
    config.attribute("oiio:UnassociatedAlpha", 1)
    source = oiio.ImageInput.open(str(path), config)
    if source is None:
        raise RuntimeError(f"cannot read {path}: {oiio.geterror()}")
    try:
        spec = source.spec()
        pixels = source.read_image(0, 0, 0, spec.nchannels, FORMATS[np.dtype(dtype)])
    finally:
        source.close()
    return np.asarray(pixels, dtype).reshape(spec.height, spec.width, spec.nchannels)
