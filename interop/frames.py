"""Points drawn straight from a GL vertex buffer (the hand-off's target) into an offscreen
framebuffer and read back: the last leg of the particle pipeline. The buffer holds float4
positions (x, y, z, w) as the simulation wrote them; the camera is orthographic down the z axis
over [-1, 1]^2, one pixel a point, so where every particle must light a pixel is known exactly
(`expected_pixels`) and a frame can be checked against the positions it was drawn from.

GL acts on the context current: the caller makes the renderer's context current (a GLSL
device's `make_current`, or moderngl's `with ctx`)."""

from __future__ import annotations

import numpy as np

VERTEX = """
#version 330 core
in vec4 in_position;
void main() { gl_Position = vec4(in_position.xy, 0.0, 1.0); }
"""
FRAGMENT = """
#version 330 core
out vec4 color;
void main() { color = vec4(1.0); }
"""
FLOAT4 = 16  # bytes a position


class PointFrame:
    """Renders `vbo` (a moderngl Buffer of float4 positions) as one-pixel points, width x height."""

    def __init__(self, ctx, vbo, width: int, height: int):
        self.ctx, self.width, self.height = ctx, int(width), int(height)
        self.program = ctx.program(vertex_shader=VERTEX, fragment_shader=FRAGMENT)
        self.vao = ctx.vertex_array(self.program, [(vbo, "4f", "in_position")])
        self.color = ctx.renderbuffer((self.width, self.height), 4)
        self.fbo = ctx.framebuffer(color_attachments=[self.color])
        self.pixels = np.empty((self.height, self.width, 3), np.uint8)

    def draw(self, count: int) -> None:
        """Clear and draw `count` points (GL commands only: nothing is waited for)."""
        self.fbo.use()
        self.ctx.viewport = (0, 0, self.width, self.height)
        self.fbo.clear(0.0, 0.0, 0.0, 1.0)
        self.vao.render(self.ctx.POINTS, vertices=count)

    def read(self) -> np.ndarray:
        """The frame as (height, width, 3) uint8, top row first (glReadPixels waits for the draw)."""
        self.fbo.read_into(self.pixels, components=3, alignment=1)
        return self.pixels[::-1]

    def release(self) -> None:
        for obj in (self.vao, self.program, self.fbo, self.color):
            obj.release()


def expected_pixels(positions: np.ndarray, width: int, height: int) -> np.ndarray:
    """(height, width) bool: the pixels the points at these (x, y) positions light, top row first.
    Points outside [-1, 1)^2 are clipped away."""
    xy = np.asarray(positions, np.float64).reshape(-1, positions.shape[-1])[:, :2]
    inside = np.all((xy >= -1.0) & (xy < 1.0), axis=1)
    cols = np.floor((xy[inside, 0] + 1.0) / 2.0 * width).astype(int).clip(0, width - 1)
    rows = np.floor((xy[inside, 1] + 1.0) / 2.0 * height).astype(int).clip(0, height - 1)
    mask = np.zeros((height, width), bool)
    mask[height - 1 - rows, cols] = True
    return mask


def _grown(mask: np.ndarray) -> np.ndarray:
    """The mask grown by one pixel in every direction (8-neighbourhood)."""
    padded = np.pad(mask, 1)
    out = np.zeros_like(mask)
    h, w = mask.shape
    for dy in (0, 1, 2):
        for dx in (0, 1, 2):
            out |= padded[dy:dy + h, dx:dx + w]
    return out


def frame_matches(frame: np.ndarray, positions: np.ndarray) -> tuple[bool, str]:
    """Whether the lit pixels of a frame are where the positions project, within one pixel
    either way (a point on a pixel edge may round to either side): every lit pixel next to a
    projected one, every projected pixel next to a lit one."""
    h, w = frame.shape[:2]
    lit = frame.reshape(h, w, -1).max(axis=2) > 0
    want = expected_pixels(positions, w, h)
    stray = int(np.count_nonzero(lit & ~_grown(want)))
    missing = int(np.count_nonzero(want & ~_grown(lit)))
    ok = bool(stray == 0 and missing == 0 and want.any() == lit.any())
    return ok, (f"{int(lit.sum())} lit pixels for {int(want.sum())} projected ones; {stray} stray, "
                f"{missing} missing")
