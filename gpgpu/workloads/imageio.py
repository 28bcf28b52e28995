"""Images in and out through OpenImageIO (extra `image`): any format OIIO reads, written back with
the input's channels, bit depth and alpha. Pixel values are blurred as stored: no colour-space
conversion (an sRGB PNG is filtered in its encoded values)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from gpgpu.errors import GpgpuError, missing_package


def _oiio():
    try:
        import OpenImageIO as oiio
    except ImportError:
        raise GpgpuError(missing_package("OpenImageIO", " (pip install 'gpgpu-bench[image]')")) from None
    return oiio


STORED = {"uint8": np.uint8, "uint16": np.uint16}  # integer formats that can stay integers in memory


@dataclass
class Picture:
    """Pixels (height, width, channels): float32 values as OIIO reports them (uint8 -> 0..1), or,
    read with stored=True, the file's own integers for uint8 / uint16 files (a quarter or half
    the memory of float32 for a photograph)."""

    pixels: np.ndarray
    channel_names: list[str]
    format: str  # the stored pixel type: uint8, uint16, half, float
    alpha_channel: int


def read(path: str | Path, stored: bool = False) -> Picture:
    oiio = _oiio()
    path = Path(path)
    if not path.exists():
        raise GpgpuError(f"image {path} does not exist")
    source = oiio.ImageInput.open(str(path))
    if source is None:
        raise GpgpuError(f"image {path} cannot be read: {oiio.geterror() or 'unsupported format'}")
    try:
        spec = source.spec()
        keep = STORED.get(str(spec.format)) if stored else None
        pixels = source.read_image(0, 0, 0, spec.nchannels, str(spec.format) if keep else oiio.FLOAT)
        if pixels is None:
            raise GpgpuError(f"image {path} cannot be read: {source.geterror()}")
    finally:
        source.close()
    pixels = np.asarray(pixels, dtype=keep or np.float32).reshape(spec.height, spec.width, spec.nchannels)
    return Picture(pixels, list(spec.channelnames), str(spec.format), spec.alpha_channel)


def write(path: str | Path, picture: Picture) -> None:
    """Write with the picture's channels and stored pixel type (OIIO rounds float values to
    integer types; integer pixels are written as they are)."""
    oiio = _oiio()
    h, w, c = picture.pixels.shape
    spec = oiio.ImageSpec(w, h, c, picture.format)
    spec.channelnames = tuple(picture.channel_names)
    spec.alpha_channel = picture.alpha_channel
    target = oiio.ImageOutput.create(str(path))
    if target is None:
        raise GpgpuError(f"cannot write {path}: {oiio.geterror() or 'no writer for that extension'}")
    try:
        if not target.open(str(path), spec):
            raise GpgpuError(f"cannot write {path}: {target.geterror()}")
        pixels = picture.pixels if picture.pixels.dtype in STORED.values() else np.asarray(picture.pixels, np.float32)
        if not target.write_image(np.ascontiguousarray(pixels)):
            raise GpgpuError(f"cannot write {path}: {target.geterror()}")
    finally:
        target.close()
