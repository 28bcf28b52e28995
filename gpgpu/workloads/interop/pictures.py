"""The image paths: source pixels into a device image object and back out (timed), then into a
file through OpenImageIO and read again (untimed): PNG for uint8, OpenEXR for float32."""

from __future__ import annotations

import tempfile
from pathlib import Path
from typing import Any, Callable

import numpy as np

from gpgpu.errors import Skip
from gpgpu.workloads.shared.caps import cap_for
from gpgpu.workloads.spec import Cell, Launch, Traffic
from interop import files, images


def file_round_trip(pixels: np.ndarray) -> np.ndarray:
    """The pixels written to a file and read back."""
    with tempfile.TemporaryDirectory(prefix="gpgpu-interop-") as folder:
        path = Path(folder) / f"image{files.suffix_for(pixels.dtype)}"
        files.write_pixels(path, pixels)
        return files.read_pixels(path, pixels.dtype)


def image_launch(cell: Cell, info, pixels: np.ndarray, out: np.ndarray, run: Callable[[], Any],
                 synchronize: Callable[[], None]) -> Launch:
    """The round trip up into the image object and back, its cap the host's memcpy (a CPU device)
    or the PCIe link (a GPU): a copy the API makes, which no kernel roof bounds."""
    if files.missing():  # the file round trip is half of what the cell checks
        raise Skip(f"the image paths end in a file: {files.missing()}")

    def outputs() -> dict[str, np.ndarray]:
        synchronize()
        return {"device": out.copy(), "file": file_round_trip(out)}

    out.fill(0xFF if out.dtype == np.uint8 else np.nan)  # poisoned: a download that writes nothing fails
    return Launch(run=run, outputs=outputs, own_traffic=Traffic(2 * pixels.nbytes, 2 * pixels.nbytes, kind="copy"),
                  launch_shape={"image": list(pixels.shape), "pixel": cell.p["pixel"],
                                "cap": cap_for(info, pixels.nbytes).as_dict()})


def source_pixels(cell: Cell, inputs) -> np.ndarray:
    return inputs[cell.p["pixel"]]


def gl_texture_launch(cell: Cell, device, inputs) -> Launch:
    pixels = source_pixels(cell, inputs)
    h, w, _ = pixels.shape
    limit = int(device.ctx.info.get("GL_MAX_TEXTURE_SIZE") or 0)
    if limit and max(h, w) > limit:
        raise Skip(f"{w}x{h} exceeds GL_MAX_TEXTURE_SIZE ({limit})")
    device.make_current()
    texture = images.gl_texture(device.ctx, pixels)
    out = np.empty_like(pixels)

    def run() -> None:
        device.make_current()
        images.to_gl_texture(pixels, texture)
        images.from_gl_texture(texture, out)

    return image_launch(cell, device.info, pixels, out, run, device.synchronize)


def cl_image_launch(cell: Cell, device, inputs) -> Launch:
    pixels = source_pixels(cell, inputs)
    h, w, _ = pixels.shape
    reason = images.cl_image_reason(device.dev, w, h)
    if reason:
        raise Skip(reason)
    image = images.cl_image(device.ctx, pixels)
    out = np.empty_like(pixels)

    def run() -> list:
        return [images.to_cl_image(device.queue, pixels, image), images.from_cl_image(device.queue, image, out)]

    return image_launch(cell, device.info, pixels, out, run, device.synchronize)


def warp_launch(cell: Cell, device, inputs) -> Launch:
    pixels = source_pixels(cell, inputs)
    array = images.warp_image(pixels, device.dev)
    out = np.empty_like(pixels)

    def run() -> None:
        images.to_warp(pixels, array)
        images.from_warp(array, out)

    return image_launch(cell, device.info, pixels, out, run, device.synchronize)
