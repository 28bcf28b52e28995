"""Pixels (height, width, 4) of uint8 or float32 into a device image object and back out:
a GL texture (RGBA8 / RGBA32F), an OpenCL image (CL_RGBA, UNORM_INT8 / FLOAT) and a Warp array
(h, w, 4). Texels are stored as given (no colour-space conversion, no normalisation on the way
back), so a round trip is bit-exact. Reading and writing files is the caller's (OpenImageIO)."""

from __future__ import annotations

import numpy as np

GL_DTYPES = {np.dtype(np.uint8): "f1", np.dtype(np.float32): "f4"}


# ---- GL ---------------------------------------------------------------------------------------
def gl_texture(ctx, pixels: np.ndarray):
    """An RGBA texture of the pixels' size and type (moderngl), nearest filtering."""
    h, w, c = pixels.shape
    texture = ctx.texture((w, h), c, dtype=GL_DTYPES[pixels.dtype])
    texture.filter = (ctx.NEAREST, ctx.NEAREST) if hasattr(ctx, "NEAREST") else texture.filter
    return texture


def to_gl_texture(pixels: np.ndarray, texture) -> None:
    """glTexSubImage2D of the whole image (row 0 of the array is GL's row 0)."""
    texture.write(np.ascontiguousarray(pixels), alignment=1)


def from_gl_texture(texture, out: np.ndarray) -> np.ndarray:
    """glGetTexImage into `out`."""
    texture.read_into(out, alignment=1)
    return out


# ---- OpenCL -----------------------------------------------------------------------------------
def cl_image(ctx, pixels: np.ndarray):
    """A CL_RGBA image of UNORM_INT8 (uint8 pixels) or FLOAT (float32) channels."""
    import pyopencl as cl

    h, w, _ = pixels.shape
    kind = cl.channel_type.UNORM_INT8 if pixels.dtype == np.uint8 else cl.channel_type.FLOAT
    return cl.create_image(ctx, cl.mem_flags.READ_WRITE, cl.ImageFormat(cl.channel_order.RGBA, kind), shape=(w, h))


def to_cl_image(queue, pixels: np.ndarray, image):
    import pyopencl as cl

    h, w, _ = pixels.shape
    return cl.enqueue_copy(queue, image, np.ascontiguousarray(pixels), origin=(0, 0), region=(w, h),
                           is_blocking=False)


def from_cl_image(queue, image, out: np.ndarray):
    import pyopencl as cl

    h, w, _ = out.shape
    return cl.enqueue_copy(queue, out, image, origin=(0, 0), region=(w, h), is_blocking=True)


def cl_image_reason(cl_device, width: int, height: int) -> str | None:
    """Why the device cannot hold a width x height image (None: it can)."""
    if not cl_device.image_support:
        return f"{cl_device.name.strip()} has no image support"
    if width > cl_device.image2d_max_width or height > cl_device.image2d_max_height:
        return (f"{width}x{height} exceeds the device's largest 2-D image "
                f"({cl_device.image2d_max_width}x{cl_device.image2d_max_height})")
    return None


# ---- Warp -------------------------------------------------------------------------------------
def warp_image(pixels: np.ndarray, device):
    """An uninitialised Warp array (h, w, 4) of the pixels' type on `device`."""
    import warp as wp

    return wp.empty(pixels.shape, dtype=wp.dtype_from_numpy(pixels.dtype), device=device)


def to_warp(pixels: np.ndarray, array) -> None:
    import warp as wp

    wp.copy(array, wp.array(np.ascontiguousarray(pixels), dtype=array.dtype, device="cpu", copy=False))


def from_warp(array, out: np.ndarray) -> np.ndarray:
    import warp as wp

    wp.copy(wp.array(out, dtype=array.dtype, device="cpu", copy=False), array)
    wp.synchronize_device(array.device)
    return out
