"""Offscreen OpenGL (3.3 core, EGL) rendering of a simulation's state: particles as round, shaded
sphere impostors sized by their radius in world units, or a triangle mesh (cloth), depth-tested,
inside the wire box of the simulation's bounds, seen by a fixed camera; read back as RGB8.

Particles are camera-facing quads drawn instanced (one per particle), not GL_POINTS: a point's
size is capped by GL_ALIASED_POINT_SIZE_RANGE (driver-dependent), a quad is exact at any size.
Each disc writes the depth of the sphere it stands for, so overlapping particles cut each other
as spheres do, and its edge is anti-aliased through alpha-to-coverage when multisampling is on.

GL acts on whichever context is current and opening a context makes it current. The renderer
works in its own standalone context or in one it is handed (a GLSL device's: `shared`), and around
every GL call it makes its context current and afterwards gives the previously current one back
(eglGetCurrent* / eglMakeCurrent), so a GL device in the same process keeps its context.
"""

from __future__ import annotations

import ctypes
import math
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any, Iterator

import numpy as np

from gpgpu.backends import missing_extra
from gpgpu.errors import GpgpuError

BACKGROUND = (0.075, 0.082, 0.098)  # linear RGB in [0, 1]; the clear colour
BOX_COLOR = (0.38, 0.41, 0.47)
FRONT_COLOR = (0.90, 0.52, 0.30)  # a mesh's front side (counter-clockwise seen from the camera)
BACK_COLOR = (0.35, 0.58, 0.90)
FOV_Y_DEG = 30.0
AZIMUTH_DEG, ELEVATION_DEG = 30.0, 22.0  # where the camera stands around the box's centre (y up)
MARGIN = 1.08  # the bounding sphere fills 1/MARGIN of the narrower field of view
SAMPLES = 4  # multisampling, where the context offers it
GL_SAMPLE_ALPHA_TO_COVERAGE = 0x809E
EGL_DRAW, EGL_READ = 0x3059, 0x305A
EGL_HINT = "install libegl1 and libgl1-mesa-dri"

SPRITE_VS = """
#version 330 core
uniform mat4 view;
uniform mat4 proj;
uniform float radius;
in vec3 in_center;
in vec3 in_color;
out vec2 v_q;
flat out vec3 v_center;
flat out vec3 v_color;
const vec2 CORNERS[4] = vec2[4](vec2(-1.0, -1.0), vec2(1.0, -1.0), vec2(-1.0, 1.0), vec2(1.0, 1.0));
void main() {
    vec2 q = CORNERS[gl_VertexID];
    vec4 c = view * vec4(in_center, 1.0);
    v_q = q;
    v_center = c.xyz;
    v_color = in_color;
    gl_Position = proj * vec4(c.xyz + vec3(q * radius, 0.0), 1.0);
}
"""

SPRITE_FS = """
#version 330 core
uniform mat4 proj;
uniform float radius;
uniform vec3 light;  // view space, normalised
in vec2 v_q;
flat in vec3 v_center;
flat in vec3 v_color;
out vec4 color;
void main() {
    float rr = dot(v_q, v_q);
    if (rr >= 1.0) discard;
    vec3 n = vec3(v_q, sqrt(1.0 - rr));
    // the depth of the sphere's surface, not of the flat quad: overlapping particles intersect
    vec4 clip = proj * vec4(v_center + n * radius, 1.0);
    gl_FragDepth = 0.5 * clip.z / clip.w + 0.5;
    float diffuse = max(dot(n, light), 0.0);
    float spec = pow(max(dot(n, normalize(light + vec3(0.0, 0.0, 1.0))), 0.0), 40.0);
    float edge = max(fwidth(rr), 1e-6);  // alpha-to-coverage smooths the rim under multisampling
    color = vec4(v_color * (0.22 + 0.78 * diffuse) + vec3(0.35 * spec), clamp((1.0 - rr) / edge, 0.0, 1.0));
}
"""

MESH_VS = """
#version 330 core
uniform mat4 view;
uniform mat4 proj;
in vec3 in_position;
in vec3 in_normal;
out vec3 v_normal;
void main() {
    v_normal = mat3(view) * in_normal;
    gl_Position = proj * (view * vec4(in_position, 1.0));
}
"""

MESH_FS = """
#version 330 core
uniform vec3 light;
uniform vec3 front_color;
uniform vec3 back_color;
in vec3 v_normal;
out vec4 color;
void main() {
    float len = length(v_normal);
    vec3 n = len > 1e-12 ? v_normal / len : vec3(0.0, 0.0, 1.0);
    vec3 base = front_color;
    if (!gl_FrontFacing) { n = -n; base = back_color; }  // both sides lit, told apart by colour
    float diffuse = max(dot(n, light), 0.0);
    float spec = pow(max(dot(n, normalize(light + vec3(0.0, 0.0, 1.0))), 0.0), 24.0);
    color = vec4(base * (0.25 + 0.75 * diffuse) + vec3(0.2 * spec), 1.0);
}
"""

LINE_VS = """
#version 330 core
uniform mat4 view;
uniform mat4 proj;
in vec3 in_position;
void main() { gl_Position = proj * (view * vec4(in_position, 1.0)); }
"""

LINE_FS = """
#version 330 core
uniform vec3 line_color;
out vec4 color;
void main() { color = vec4(line_color, 1.0); }
"""


# ---- the camera -----------------------------------------------------------------------------
def _normalize(v: np.ndarray) -> np.ndarray:
    length = float(np.linalg.norm(v))
    return v / length if length > 0 else v


def look_at(eye: np.ndarray, target: np.ndarray, up: np.ndarray) -> np.ndarray:
    f = _normalize(target - eye)
    s = _normalize(np.cross(f, up))
    u = np.cross(s, f)
    view = np.eye(4)
    view[0, :3], view[1, :3], view[2, :3] = s, u, -f
    view[:3, 3] = -view[:3, :3] @ eye
    return view


def perspective(fovy_deg: float, aspect: float, near: float, far: float) -> np.ndarray:
    t = 1.0 / math.tan(math.radians(fovy_deg) / 2)
    proj = np.zeros((4, 4))
    proj[0, 0], proj[1, 1] = t / aspect, t
    proj[2, 2], proj[2, 3] = (far + near) / (near - far), 2 * far * near / (near - far)
    proj[3, 2] = -1.0
    return proj


@dataclass(frozen=True)
class Camera:
    """A fixed perspective camera (y up) framing a world box: it looks at the box's centre from
    AZIMUTH_DEG / ELEVATION_DEG, far enough that the box's bounding sphere (grown by a particle
    radius) fits the narrower field of view."""

    view: np.ndarray  # 4x4 float64, world -> view
    proj: np.ndarray  # 4x4 float64, view -> clip
    width: int
    height: int
    center: np.ndarray
    distance: float

    @classmethod
    def framing(cls, lo, hi, radius: float, width: int, height: int) -> Camera:
        lo, hi = np.asarray(lo, np.float64).reshape(3), np.asarray(hi, np.float64).reshape(3)
        if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi)) and np.all(hi >= lo)):
            raise GpgpuError(f"the simulation's bounds must be finite with lo <= hi, got {lo} .. {hi}")
        center = (lo + hi) / 2
        sphere = float(np.linalg.norm(hi - lo)) / 2 + max(float(radius), 0.0)
        sphere = sphere if sphere > 0 else 1.0
        aspect = width / height
        half_y = math.radians(FOV_Y_DEG) / 2
        half = min(half_y, math.atan(math.tan(half_y) * aspect))
        distance = MARGIN * sphere / math.sin(half)
        az, el = math.radians(AZIMUTH_DEG), math.radians(ELEVATION_DEG)
        direction = np.array([math.sin(az) * math.cos(el), math.sin(el), math.cos(az) * math.cos(el)])
        view = look_at(center + distance * direction, center, np.array([0.0, 1.0, 0.0]))
        near, far = max(distance - 1.5 * sphere, distance * 1e-3), distance + 1.5 * sphere
        return cls(view, perspective(FOV_Y_DEG, aspect, near, far), width, height, center, distance)

    def project(self, points: np.ndarray) -> np.ndarray:
        """(n, 3) world points -> (n, 2) image coordinates (x right, y down from the top row, in
        pixels: pixel (col, row) covers [col, col + 1) x [row, row + 1)), as the frames are written."""
        p = np.c_[np.asarray(points, np.float64).reshape(-1, 3), np.ones(len(points))]
        clip = p @ (self.proj @ self.view).T
        ndc = clip[:, :2] / clip[:, 3:4]
        return np.c_[(ndc[:, 0] + 1) / 2 * self.width, (1 - ndc[:, 1]) / 2 * self.height]

    def pixel_radius(self, point: np.ndarray, radius: float) -> float:
        """How many pixels a particle of `radius` at `point` spans from its centre to its rim."""
        depth = -(self.view @ np.r_[np.asarray(point, np.float64).reshape(3), 1.0])[2]
        return float(radius * self.proj[1, 1] * self.height / 2 / depth)

    def light(self) -> np.ndarray:
        """A light from above, behind and left of the camera, in view space."""
        return _normalize(np.array([-0.35, 0.65, 0.68]))


def palette(n: int) -> np.ndarray:
    """(n, 3) float32 colours along a viridis-like ramp, by particle index: a particle keeps its
    colour from frame to frame, so mixing shows."""
    stops = np.array([[0.42, 0.16, 0.60], [0.26, 0.38, 0.70], [0.13, 0.62, 0.60], [0.40, 0.80, 0.38],
                      [0.99, 0.91, 0.14]])  # viridis's dark end lifted off the dark background
    t = np.linspace(0.0, 1.0, max(n, 1))[:n] if n > 1 else np.zeros(n)
    x = t * (len(stops) - 1)
    i = np.minimum(x.astype(int), len(stops) - 2)
    f = (x - i)[:, None]
    return ((1 - f) * stops[i] + f * stops[i + 1]).astype(np.float32)


def vertex_normals(positions: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """Area-weighted vertex normals (the triangles' cross products summed per vertex)."""
    a, b, c = (positions[triangles[:, k]].astype(np.float64) for k in range(3))
    face = np.cross(b - a, c - a)
    out = np.empty((len(positions), 3), np.float32)
    flat = triangles.reshape(-1)
    for axis in range(3):
        out[:, axis] = np.bincount(flat, weights=np.repeat(face[:, axis], 3), minlength=len(positions))
    return out


def box_edges(lo, hi) -> np.ndarray:
    """The 12 edges of the box as 24 line vertices."""
    lo, hi = np.asarray(lo, np.float32).reshape(3), np.asarray(hi, np.float32).reshape(3)
    corners = np.array([[(hi if (k >> d) & 1 else lo)[d] for d in range(3)] for k in range(8)], np.float32)
    edges = [(k, k | (1 << d)) for k in range(8) for d in range(3) if not (k >> d) & 1]
    return corners[np.array(edges).reshape(-1)]


# ---- EGL: which context is current ------------------------------------------------------------
class _EGL:
    def __init__(self) -> None:
        lib = ctypes.CDLL("libEGL.so.1")
        for name in ("eglGetCurrentDisplay", "eglGetCurrentContext"):
            getattr(lib, name).restype = ctypes.c_void_p
        lib.eglGetCurrentSurface.restype = ctypes.c_void_p
        lib.eglGetCurrentSurface.argtypes = [ctypes.c_int]
        lib.eglMakeCurrent.restype = ctypes.c_uint
        lib.eglMakeCurrent.argtypes = [ctypes.c_void_p] * 4
        self.lib = lib

    def current(self) -> tuple[int | None, int | None, int | None, int | None]:
        lib = self.lib
        return (lib.eglGetCurrentDisplay(), lib.eglGetCurrentSurface(EGL_DRAW), lib.eglGetCurrentSurface(EGL_READ),
                lib.eglGetCurrentContext())

    def restore(self, saved: tuple) -> None:
        """Make `saved` current again; where nothing was current, leave ours (harmless)."""
        display, draw, read, context = saved
        if context and display and self.current()[3] != context:
            self.lib.eglMakeCurrent(display, draw, read, context)


def availability() -> str | None:
    """None when a GL 3.3 context can be made through EGL here, else the reason."""
    try:
        import moderngl
    except ImportError:
        return missing_extra("glsl", "moderngl")
    try:
        ctypes.CDLL("libEGL.so.1")
    except OSError:
        return f"libEGL.so.1 not found ({EGL_HINT})"
    egl = _EGL()
    saved = egl.current()
    try:
        moderngl.create_standalone_context(require=330, backend="egl").release()
        return None
    except Exception as exc:
        first = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
        return f"no EGL OpenGL 3.3 context: {first} ({EGL_HINT})"
    finally:
        egl.restore(saved)


# ---- the renderer ---------------------------------------------------------------------------
class Renderer:
    """Renders frames of one size. `ctx`: a moderngl context to share (a GLSL device's), or None
    for a standalone context of its own. Call close() (or use `with`)."""

    def __init__(self, width: int, height: int, ctx: Any = None, samples: int = SAMPLES):
        reason = None if ctx is not None else availability()
        if reason:
            raise GpgpuError(f"cannot render frames: {reason}")
        import moderngl

        self._mgl = moderngl
        self.width, self.height = int(width), int(height)
        self._egl = _EGL()
        saved = self._egl.current()
        self.shared = ctx is not None
        try:
            # opening a context makes it current: the caller's is given back below
            self.ctx = ctx if ctx is not None else moderngl.create_standalone_context(require=330, backend="egl")
        finally:
            self._egl.restore(saved)
        self._objects: list[Any] = []
        self._sprites: dict[str, Any] = {}
        self._mesh: dict[str, Any] = {}
        self._box = None
        with self.current():
            limit = int(self.ctx.info.get("GL_MAX_RENDERBUFFER_SIZE") or 0)
            dims = self.ctx.info.get("GL_MAX_VIEWPORT_DIMS") or (limit, limit)
            biggest = min(limit or 2**30, int(dims[0]), int(dims[1]))
            if max(self.width, self.height) > biggest:
                self.close()
                raise GpgpuError(f"--size {self.width}x{self.height}: this GL ({self.renderer}) renders at most "
                                 f"{biggest} pixels a side")
            self.samples = min(samples, int(self.ctx.max_samples or 0))
            self.samples = self.samples if self.samples >= 2 else 0
            self._programs()
            self._framebuffers()

    @property
    def renderer(self) -> str:
        return self.ctx.info["GL_RENDERER"].strip()

    @contextmanager
    def current(self) -> Iterator[None]:
        """This renderer's context current for the block; the one current before is given back."""
        saved = self._egl.current()
        self.ctx.__enter__()
        try:
            yield
        finally:
            self._egl.restore(saved)

    def _keep(self, obj):
        self._objects.append(obj)
        return obj

    def _programs(self) -> None:
        self.sprite_program = self._keep(self.ctx.program(vertex_shader=SPRITE_VS, fragment_shader=SPRITE_FS))
        self.mesh_program = self._keep(self.ctx.program(vertex_shader=MESH_VS, fragment_shader=MESH_FS))
        self.line_program = self._keep(self.ctx.program(vertex_shader=LINE_VS, fragment_shader=LINE_FS))

    def _framebuffers(self) -> None:
        size = (self.width, self.height)
        ctx = self.ctx
        self.resolved = self._keep(ctx.framebuffer(color_attachments=[self._keep(ctx.renderbuffer(size, 4))]))
        if self.samples:
            self.target = self._keep(ctx.framebuffer(
                color_attachments=[self._keep(ctx.renderbuffer(size, 4, samples=self.samples))],
                depth_attachment=self._keep(ctx.depth_renderbuffer(size, samples=self.samples))))
        else:
            self.target = self._keep(ctx.framebuffer(color_attachments=self.resolved.color_attachments,
                                                     depth_attachment=self._keep(ctx.depth_renderbuffer(size))))

    @staticmethod
    def _set(program, **values) -> None:
        for name, value in values.items():
            if name not in program:
                continue  # a uniform the linker dropped
            if isinstance(value, np.ndarray) and value.shape == (4, 4):
                program[name].write(value.T.astype(np.float32).tobytes())  # GL wants column-major
            elif isinstance(value, np.ndarray):
                program[name].value = tuple(float(v) for v in value)
            else:
                program[name].value = value

    def render(self, camera: Camera, positions: np.ndarray, radius: float, triangles: np.ndarray | None = None,
               bounds: tuple | None = None) -> np.ndarray:
        """One frame as (height, width, 3) uint8, top row first. Non-finite positions are left out
        (with the triangles that use them)."""
        positions = np.asarray(positions, np.float32).reshape(-1, 3)
        finite = np.all(np.isfinite(positions), axis=1)
        with self.current():
            ctx = self.ctx
            self.target.use()
            ctx.viewport = (0, 0, self.width, self.height)
            self.target.clear(*BACKGROUND, 1.0, depth=1.0)
            ctx.enable(self._mgl.DEPTH_TEST)
            common = {"view": camera.view, "proj": camera.proj, "light": camera.light()}
            try:
                if bounds is not None:
                    self._draw_box(bounds, common)
                if triangles is not None:
                    self._draw_mesh(positions, finite, np.asarray(triangles, np.uint32).reshape(-1, 3), common)
                else:
                    self._draw_sprites(positions[finite], float(radius), common)
                if self.samples:
                    ctx.copy_framebuffer(self.resolved, self.target)  # resolves the samples
                data = self.resolved.read(components=3, alignment=1)
            finally:
                ctx.disable(self._mgl.DEPTH_TEST)
            error = ctx.error
            if error != "GL_NO_ERROR":
                raise GpgpuError(f"rendering a frame failed: {error}")
        return np.frombuffer(data, np.uint8).reshape(self.height, self.width, 3)[::-1].copy()

    def _buffer(self, store: dict, key: str, data: np.ndarray):
        """A buffer of the store holding `data`, grown (and the store's vertex array dropped) when
        it is too small."""
        raw = np.ascontiguousarray(data).tobytes()
        buf = store.get(key)
        if buf is None or buf.size < max(len(raw), 4):
            if buf is not None:
                buf.release()
            if store.get("vao") is not None:
                store.pop("vao").release()
            buf = store[key] = self.ctx.buffer(reserve=max(len(raw), 4), dynamic=True)
        if raw:
            buf.write(raw)
        return buf

    def _draw_sprites(self, centers: np.ndarray, radius: float, common: dict) -> None:
        n = len(centers)
        if n == 0:
            return
        store = self._sprites
        if store.get("n") != n:  # colours by index: remade only when the count changes
            self._buffer(store, "colors", palette(n))
            store["n"] = n
        self._buffer(store, "centers", centers)
        if store.get("vao") is None:
            store["vao"] = self.ctx.vertex_array(self.sprite_program, [(store["centers"], "3f/i", "in_center"),
                                                                       (store["colors"], "3f/i", "in_color")])
        self._set(self.sprite_program, radius=radius, **common)
        if self.samples:
            self.ctx.enable_direct(GL_SAMPLE_ALPHA_TO_COVERAGE)
        try:
            store["vao"].render(self._mgl.TRIANGLE_STRIP, vertices=4, instances=n)
        finally:
            if self.samples:
                self.ctx.disable_direct(GL_SAMPLE_ALPHA_TO_COVERAGE)

    def _draw_mesh(self, positions: np.ndarray, finite: np.ndarray, triangles: np.ndarray, common: dict) -> None:
        if len(triangles) and int(triangles.max()) >= len(positions):
            raise GpgpuError(f"triangles() names vertex {int(triangles.max())} of {len(positions)} positions")
        triangles = triangles[np.all(finite[triangles], axis=1)] if len(triangles) else triangles
        if len(triangles) == 0:
            return
        clean = np.where(finite[:, None], positions, 0.0).astype(np.float32)
        store = self._mesh
        self._buffer(store, "positions", clean)
        self._buffer(store, "normals", vertex_normals(clean, triangles))
        self._buffer(store, "indices", triangles.astype(np.uint32))
        if store.get("vao") is None:
            store["vao"] = self.ctx.vertex_array(
                self.mesh_program, [(store["positions"], "3f", "in_position"), (store["normals"], "3f", "in_normal")],
                index_buffer=store["indices"], index_element_size=4)
        self._set(self.mesh_program, front_color=np.array(FRONT_COLOR), back_color=np.array(BACK_COLOR), **common)
        store["vao"].render(self._mgl.TRIANGLES, vertices=3 * len(triangles))

    def _draw_box(self, bounds: tuple, common: dict) -> None:
        if self._box is None:
            buf = self._keep(self.ctx.buffer(box_edges(*bounds).tobytes()))
            self._box = self._keep(self.ctx.vertex_array(self.line_program, [(buf, "3f", "in_position")]))
        self._set(self.line_program, line_color=np.array(BOX_COLOR), view=common["view"], proj=common["proj"])
        self._box.render(self._mgl.LINES)

    def close(self) -> None:
        """Release what was made here; a context of its own is released too (a shared one is the
        device's to release)."""
        if self.ctx is None:
            return
        with self.current():
            for store in (self._sprites, self._mesh):
                for key in ("vao", "centers", "colors", "positions", "normals", "indices"):
                    if store.get(key) is not None:
                        store.pop(key).release()
            for obj in reversed(self._objects):
                obj.release()
            self._objects.clear()
            if not self.shared:
                self.ctx.release()
        self.ctx = None

    def __enter__(self) -> Renderer:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
