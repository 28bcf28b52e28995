"""`gpgpu simulate`: a fake simulation workload (points bouncing in a box, a waving cloth grid, a
step that raises) on a fake kernel device, rendered through OpenGL (EGL) into PNG frames, a strip
and simulate.json; the renderer's geometry (where a point lands, how big, depth); a simulation on
the real GLSL device with the renderer sharing its context or owning one; one-line errors."""

from __future__ import annotations

import json
import sys
import types
from pathlib import Path

import imageio.v3 as iio
import numpy as np
import pytest

from gpgpu import backends, cli, workloads
from gpgpu.commands import render_points, simulate
from gpgpu.workloads.axes import Axis
from gpgpu.workloads.spec import Variant, Workload

PACKAGE = "simfake_pkg"
BG = np.rint(np.array(render_points.BACKGROUND) * 255).astype(int)


# ---- the fake workload, its simulation and a fake kernel device ------------------------------
class FakeSpec(Workload):
    """Only what simulate reads: axes, variants, the package beside which simulation.py lives."""


SPEC = FakeSpec(
    "simfake", "a fake simulation (test fixture)",
    [Axis("n", "int", (300,), minimum=1, maximum=100_000), Axis("fail_at", "int", (0,), minimum=0),
     Axis("interrupt", "int", (0,), minimum=0, maximum=1),
     Axis("grid", "int", (12,), minimum=2, maximum=256)],
    problem_axes=("n",),
    variants=[Variant("box", "points bouncing in a box", ("fail_at", "interrupt")),
              Variant("cloth", "a waving grid", ("grid",)),
              Variant("glsl-box", "points stepped by a compute shader on the GLSL device")],
    input_axes=("n",), order=999)
SPEC.package = PACKAGE


class Box:
    """n points bouncing in [-1, 1]^3; step number `fail_at` raises (0: never), or stands for a
    Ctrl-C (`interrupt`)."""

    bounds = (np.full(3, -1.0), np.full(3, 1.0))
    radius = 0.04
    name = "fake box"

    def __init__(self, n: int, seed: int, fail_at: int, interrupt: int = 0):
        rng = np.random.default_rng(seed)
        self.p = rng.uniform(-0.9, 0.9, (n, 3)).astype(np.float32)
        self.v = rng.normal(0, 0.05, (n, 3)).astype(np.float32)
        self.fail_at, self.interrupt, self.steps = fail_at, interrupt, 0

    def step(self) -> None:
        self.steps += 1
        if self.steps == self.fail_at and self.interrupt:
            raise KeyboardInterrupt
        if self.steps == self.fail_at:
            raise RuntimeError(f"step {self.steps} blew up on purpose")
        self.p += self.v
        out = np.abs(self.p) > 1
        self.v[out] *= -1
        self.p = np.clip(self.p, -1, 1)

    def positions(self) -> np.ndarray:
        return self.p.copy()


class Cloth:
    """A g x g grid in the xz plane waving in y, with two triangles per square."""

    bounds = (np.array([-1.0, -0.5, -1.0]), np.array([1.0, 0.5, 1.0]))
    radius = 0.02
    name = "fake cloth"

    def __init__(self, g: int):
        self.x, self.z = (a.ravel() for a in np.meshgrid(np.linspace(-1, 1, g), np.linspace(-1, 1, g)))
        self.t = 0.0
        idx = np.arange(g * g).reshape(g, g)
        a, b, c, d = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel()
        self.tris = np.r_[np.c_[a, c, b], np.c_[b, c, d]].astype(np.uint32)

    def step(self) -> None:
        self.t += 0.4

    def positions(self) -> np.ndarray:
        y = 0.3 * np.sin(3 * self.x + self.t) * np.cos(2 * self.z)
        return np.c_[self.x, y, self.z].astype(np.float32)

    def triangles(self) -> np.ndarray:
        return self.tris


GLSL_STEP = """
#version 430
layout(local_size_x = 64) in;
layout(std430, binding = 0) buffer P { vec4 p[]; };
layout(std430, binding = 1) buffer V { vec4 v[]; };
uniform uint n;
void main() {
    uint i = gl_GlobalInvocationID.x;
    if (i >= n) return;
    vec3 q = p[i].xyz + v[i].xyz;
    vec3 out_ = step(vec3(1.0), abs(q));
    v[i].xyz *= vec3(1.0) - 2.0 * out_;
    p[i].xyz = clamp(q, -1.0, 1.0);
}
"""


class GLSLBox(Box):
    """The box stepped by a compute shader in the GLSL device's context. It never makes that
    context current itself: it relies on the renderer giving it back after every frame."""

    name = "fake box on the GLSL device"

    def __init__(self, device, n: int, seed: int):
        super().__init__(n, seed, 0)
        ctx = device.ctx
        self.n, self.ctx = n, ctx
        self.pbuf = ctx.buffer(np.c_[self.p, np.zeros(n, np.float32)].tobytes())
        self.vbuf = ctx.buffer(np.c_[self.v, np.zeros(n, np.float32)].tobytes())
        self.shader = ctx.compute_shader(GLSL_STEP)
        self.shader["n"].value = n

    def step(self) -> None:
        self.pbuf.bind_to_storage_buffer(0)
        self.vbuf.bind_to_storage_buffer(1)
        self.shader.run((self.n + 63) // 64)

    def positions(self) -> np.ndarray:
        self.ctx.memory_barrier()
        return np.frombuffer(self.pbuf.read(), np.float32).reshape(self.n, 4)[:, :3].copy()

    def close(self) -> None:
        for obj in (self.pbuf, self.vbuf, self.shader):
            obj.release()


def fake_simulation(device, variant: str, params: dict, seed: int):
    if variant == "cloth":
        return Cloth(params["grid"])
    if variant == "glsl-box":
        return GLSLBox(device, params["n"], seed)
    return Box(params["n"], seed, params["fail_at"], params["interrupt"])


class FakeDevice:
    def __init__(self, slug: str = "simdev:fake"):
        self.info = types.SimpleNamespace(slug=slug, backend="simdev", name="fake device")
        self.closed = False

    def synchronize(self) -> None:
        pass

    def close(self) -> None:
        self.closed = True


@pytest.fixture(autouse=True)
def fake(monkeypatch):
    """simfake in the workload registry with its simulation module; kernel backends `simdev` (one
    device) and `gone` (unavailable) ahead of the real ones."""
    workloads.names()  # discovery first, so the fake is an addition
    monkeypatch.setitem(workloads._registry, SPEC.name, SPEC)
    package = types.ModuleType(PACKAGE)
    package.__path__ = []
    module = types.ModuleType(f"{PACKAGE}.simulation")
    module.simulation = fake_simulation
    monkeypatch.setitem(sys.modules, PACKAGE, package)
    monkeypatch.setitem(sys.modules, f"{PACKAGE}.simulation", module)
    simdev = types.ModuleType("simdev")
    simdev.availability = lambda: None
    simdev.open_devices = lambda: [FakeDevice(), FakeDevice("simdev:other")]
    gone = types.ModuleType("gone")
    gone.availability = lambda: "no driver here"
    gone.open_devices = lambda: []
    monkeypatch.setitem(backends._registered, "simdev", simdev)
    monkeypatch.setitem(backends._registered, "gone", gone)
    monkeypatch.setattr(backends, "BACKENDS", ["gone", "simdev", *backends.BACKENDS])
    monkeypatch.setattr(backends, "KERNEL_BACKENDS", ["gone", "simdev", *backends.KERNEL_BACKENDS])


@pytest.fixture(scope="module")
def gl():
    reason = render_points.availability()
    if reason:
        pytest.skip(f"no OpenGL through EGL here: {reason}")


def run(capsys, *args: str) -> tuple[int, str, str]:
    code = cli.main(["simulate", *args])
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def lit(pixels: np.ndarray) -> np.ndarray:
    """Pixels that are not the background."""
    return np.any(np.abs(pixels.astype(int) - BG) > 6, axis=2)


# ---- frames, strip, simulate.json -----------------------------------------------------------
def test_frames_strip_and_json(gl, tmp_path, capsys):
    out = tmp_path / "box"
    code, stdout, stderr = run(capsys, "simfake", "--frames", "10", "--out", str(out), "--backend", "simdev",
                               "--size", "320x240", "--steps-per-frame", "2", "--seed", "7", "--set", "n=400")
    assert code == 0, stderr
    frames = [iio.imread(out / f"frame_{i:04d}.png") for i in range(10)]
    assert not (out / "frame_0010.png").exists()
    for pixels in frames:
        assert pixels.shape == (240, 320, 3) and pixels.dtype == np.uint8
        assert 0.02 < lit(pixels).mean() < 0.6  # points and the box show; most is background
    assert not np.array_equal(frames[0], frames[-1])  # the points moved
    strip = iio.imread(out / "strip.png")
    assert strip.shape == (180, 8 * 240 + 7 * simulate.STRIP_GAP, 3)  # 320x240 -> 240x180, 8 of 10 frames
    meta = json.loads((out / "simulate.json").read_text())
    assert meta["workload"] == "simfake" and meta["variant"] == "box" and meta["device"] == "simdev:fake"
    assert meta["params"] == {"n": 400, "fail_at": 0, "interrupt": 0} and meta["seed"] == 7
    assert meta["simulation"] == "fake box"
    assert meta["frames"] == meta["frames_written"] == 10 and meta["steps_per_frame"] == 2 and meta["steps"] == 18
    assert meta["status"] == "complete" and meta["error"] is None and meta["points"] == 400
    assert meta["wall_s_per_step"] > 0 and len(meta["step_wall_s"]) == 9
    assert meta["files"]["frames"] == [f"frame_{i:04d}.png" for i in range(10)]
    assert meta["files"]["strip"]["frames"] == [0, 1, 3, 4, 5, 6, 8, 9]
    assert meta["frame_size"] == [320, 240] and meta["render"]["kind"] == "particles"
    lines = stdout.strip().splitlines()
    assert len(lines) == 4 and "10 frames 320x240" in lines[0] and "strip.png" in lines[1]
    assert "data:image/png;base64," in (out / "simulate.html").read_text()
    assert "(strip.png)" in (out / "simulate.md").read_text()
    assert not [p for p in out.iterdir() if ".partial" in p.name]


def test_the_first_frame_is_the_initial_state_and_one_frame_takes_no_step(gl, tmp_path, capsys):
    code, _, stderr = run(capsys, "simfake", "--frames", "1", "--out", str(tmp_path), "--backend", "simdev",
                          "--size", "64x48", "--set", "fail_at=1")  # the first step would raise
    assert code == 0, stderr
    meta = json.loads((tmp_path / "simulate.json").read_text())
    assert meta["steps"] == 0 and meta["wall_s_per_step"] is None and meta["files"]["strip"]["frames"] == [0]
    assert iio.imread(tmp_path / "strip.png").shape == (48, 64, 3)


def test_a_cloth_grid_renders_as_a_shaded_mesh(gl, tmp_path, capsys):
    code, _, stderr = run(capsys, "simfake", "--variant", "cloth", "--frames", "3", "--out", str(tmp_path),
                          "--backend", "simdev", "--size", "200x150", "--set", "grid=16")
    assert code == 0, stderr
    meta = json.loads((tmp_path / "simulate.json").read_text())
    assert meta["render"]["kind"] == "mesh" and meta["triangles"] == 2 * 15 * 15 and meta["points"] == 256
    pixels = iio.imread(tmp_path / "frame_0001.png")
    surface = lit(pixels)
    assert surface.mean() > 0.08  # a surface, not a few dots
    shades = pixels[surface & (pixels.max(axis=2) > 60)]
    assert len(np.unique(shades // 8, axis=0)) > 10  # lit by its normals, not flat


def test_frames_already_written_are_kept_when_a_later_step_raises(gl, tmp_path, capsys):
    code, stdout, stderr = run(capsys, "simfake", "--frames", "20", "--out", str(tmp_path), "--backend", "simdev",
                               "--size", "96x64", "--steps-per-frame", "2", "--set", "fail_at=13")
    assert code == 1
    lines = [line for line in stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("gpgpu: error: ") and "Traceback" not in stderr
    assert "step 13" in lines[0] and "blew up on purpose" in lines[0] and "7 frames kept" in lines[0]
    assert sorted(p.name for p in tmp_path.glob("frame_*.png")) == [f"frame_{i:04d}.png" for i in range(7)]
    for i in range(7):
        assert iio.imread(tmp_path / f"frame_{i:04d}.png").shape == (64, 96, 3)
    meta = json.loads((tmp_path / "simulate.json").read_text())
    assert meta["status"] == "failed" and "step 13" in meta["error"] and meta["frames_written"] == 7
    assert meta["steps"] == 12 and meta["files"]["strip"]["frames"] == [0, 1, 2, 3, 4, 5, 6]  # spread over 7
    strip = iio.imread(tmp_path / "strip.png")
    assert strip.shape == (64, 7 * 96 + 6 * simulate.STRIP_GAP, 3)
    assert np.array_equal(strip[:, 96 + simulate.STRIP_GAP: 2 * 96 + simulate.STRIP_GAP],
                          iio.imread(tmp_path / "frame_0001.png"))  # read back: frame 1 was not planned
    assert not [p for p in tmp_path.iterdir() if ".partial" in p.name]


def test_an_interrupt_keeps_the_frames_and_says_so(gl, tmp_path, capsys):
    code, _, stderr = run(capsys, "simfake", "--frames", "5", "--out", str(tmp_path), "--backend", "simdev",
                          "--size", "48x32", "--set", "fail_at=3", "--set", "interrupt=1")
    assert code == 130 and "gpgpu: interrupted at step 3" in stderr and "3 frames kept" in stderr
    assert len(list(tmp_path.glob("frame_*.png"))) == 3
    assert json.loads((tmp_path / "simulate.json").read_text())["status"] == "interrupted"


def test_without_openimageio_frames_go_through_imageio_and_it_says_so(gl, tmp_path, capsys, monkeypatch):
    monkeypatch.setitem(sys.modules, "OpenImageIO", None)  # import OpenImageIO -> ImportError
    code, _, stderr = run(capsys, "simfake", "--frames", "2", "--out", str(tmp_path), "--backend", "simdev",
                          "--size", "64x48")
    assert code == 0 and "OpenImageIO is not installed: PNGs written through imageio" in stderr
    assert iio.imread(tmp_path / "frame_0001.png").shape == (48, 64, 3)
    assert json.loads((tmp_path / "simulate.json").read_text())["image_writer"].startswith("imageio")


def test_the_default_device_is_the_first_of_the_first_available_kernel_backend(gl, tmp_path, capsys):
    code, _, stderr = run(capsys, "simfake", "--frames", "1", "--out", str(tmp_path), "--size", "32x32")
    assert code == 0, stderr  # `gone` is first and unavailable
    assert json.loads((tmp_path / "simulate.json").read_text())["device"] == "simdev:fake"
    code, _, stderr = run(capsys, "simfake", "--frames", "1", "--out", str(tmp_path), "--size", "32x32",
                          "--device", "simdev:other")
    assert code == 0, stderr
    assert json.loads((tmp_path / "simulate.json").read_text())["device"] == "simdev:other"


# ---- the renderer's geometry ------------------------------------------------------------------
W, H = 200, 150
LO, HI = np.full(3, -1.0), np.full(3, 1.0)


@pytest.fixture(scope="module")
def renderer(gl):
    with render_points.Renderer(W, H) as r:
        yield r


def blob(pixels: np.ndarray) -> tuple[float, float, int, int]:
    """Centroid (x, y) of the lit pixels, their width and height in pixels."""
    rows, cols = np.nonzero(lit(pixels))
    assert len(rows), "nothing was drawn"
    return cols.mean() + 0.5, rows.mean() + 0.5, cols.max() - cols.min() + 1, rows.max() - rows.min() + 1


def test_a_point_lands_where_the_camera_projects_it_at_its_projected_size(renderer):
    radius = 0.15
    camera = render_points.Camera.framing(LO, HI, radius, W, H)
    x, y, width, height = blob(renderer.render(camera, np.zeros((1, 3), np.float32), radius))
    assert abs(x - W / 2) <= 1 and abs(y - H / 2) <= 1  # the box's centre is the image's centre
    # a pinhole: radius r at distance d spans r / d / tan(fov_y / 2) of half the image's height
    diameter = 2 * radius / camera.distance / np.tan(np.radians(render_points.FOV_Y_DEG) / 2) * H / 2
    assert abs(diameter - 2 * camera.pixel_radius(np.zeros(3), radius)) < 1e-9
    assert 8 < diameter and abs(width - diameter) <= 2 and abs(height - diameter) <= 2, (width, height, diameter)
    _, y_up, _, _ = blob(renderer.render(camera, np.array([[0, 0.5, 0]], np.float32), radius))
    assert y_up < H / 2 - 5  # up in the world is up in the image (rows are written top first)
    for point in ([0.7, -0.4, 0.2], [-0.8, 0.6, -0.5], [0.3, 0.9, 0.9]):
        want = camera.project(np.array([point]))[0]
        x, y, _, _ = blob(renderer.render(camera, np.array([point], np.float32), radius))
        assert abs(x - want[0]) <= 1.5 and abs(y - want[1]) <= 1.5, (point, (x, y), want)


def test_the_nearer_particle_hides_the_farther_whatever_the_order(renderer):
    radius = 0.15
    camera = render_points.Camera.framing(LO, HI, radius, W, H)
    toward_camera = camera.view[2, :3]  # the view's +z axis in world coordinates
    near, far = 0.4 * toward_camera, -0.4 * toward_camera
    colors = render_points.palette(2)  # index 0 purple (blue > green), index 1 yellow (green > blue)
    assert colors[0, 2] > colors[0, 1] and colors[1, 1] > colors[1, 2]
    for order, front in (([far, near], 1), ([near, far], 0)):
        pixels = renderer.render(camera, np.array(order, np.float32), radius).astype(int)
        r, g, b = pixels[H // 2, W // 2]
        assert (g > b) == (front == 1), (order, pixels[H // 2, W // 2])


def test_non_finite_positions_are_left_out(renderer):
    camera = render_points.Camera.framing(LO, HI, 0.05, W, H)
    points = np.array([[0, 0, 0], [np.nan, 0, 0], [np.inf, 1, 1]], np.float32)
    x, y, _, _ = blob(renderer.render(camera, points, 0.05))
    assert abs(x - W / 2) <= 1 and abs(y - H / 2) <= 1


def test_downscale_is_a_box_filter():
    pixels = np.zeros((4, 6, 3), np.uint8)
    pixels[:2, :3] = 200
    small = simulate.downscale(pixels, 2, 2)
    assert small.shape == (2, 2, 3) and small[0, 0, 0] == 200 and small[1, 1, 0] == 0
    assert simulate.downscale(pixels, 3, 1)[0, :, 0].tolist() == [100, 50, 0]
    assert simulate.strip_frames(3) == [0, 1, 2] and simulate.strip_frames(100)[-1] == 99


# ---- a simulation on the GLSL device: one context shared, or two ------------------------------
def test_a_glsl_simulation_renders_in_a_shared_or_a_second_context(gl, tmp_path, capsys):
    if backends.availability("glsl") is not None:
        pytest.skip(f"glsl unavailable: {backends.availability('glsl')}")
    got = {}
    for mode in ("shared", "own"):
        out = tmp_path / mode
        code, _, stderr = run(capsys, "simfake", "--variant", "glsl-box", "--frames", "4", "--out", str(out),
                              "--backend", "glsl", "--size", "120x90", "--steps-per-frame", "3",
                              "--render-context", mode)
        assert code == 0, stderr
        meta = json.loads((out / "simulate.json").read_text())
        assert meta["device"].startswith("glsl:") and meta["steps"] == 9
        assert meta["render"]["context"] == ("shared with the device" if mode == "shared" else "its own")
        got[mode] = [iio.imread(out / f"frame_{i:04d}.png") for i in range(4)]
    for shared, own in zip(got["shared"], got["own"]):
        assert np.mean(shared != own) < 0.002  # same positions, same pictures: the device kept its context
    assert not np.array_equal(got["own"][0], got["own"][-1])  # the compute shader moved the points


# ---- one-line errors ------------------------------------------------------------------------
def one_line_error(code: int, stderr: str, *needles: str) -> str:
    assert code == 2, (code, stderr)
    lines = [line for line in stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("gpgpu: error: "), stderr
    assert "Traceback" not in stderr
    for needle in needles:
        assert needle in lines[0], (needle, lines[0])
    return lines[0]


@pytest.mark.parametrize("args, needles", [
    (["nope", "--frames", "2"], ["unknown simulation workload 'nope'", "valid:", "simfake"]),
    (["blur", "--frames", "2"], ["workload blur has no simulation", "simfake"]),
    (["simfake", "--frames", "0"], ["--frames takes an integer >= 1, got 0"]),
    (["simfake", "--frames", "2", "--steps-per-frame", "-1"], ["--steps-per-frame takes an integer >= 1"]),
    (["simfake", "--frames", "2", "--size", "640"], ["--size takes WIDTHxHEIGHT", "'640'"]),
    (["simfake", "--frames", "2", "--size", "8x8"], ["--size takes WIDTHxHEIGHT", "16..8192"]),
    (["simfake", "--frames", "2", "--size", "axb"], ["--size takes WIDTHxHEIGHT"]),
    (["simfake", "--frames", "2", "--variant", "spiral"], ["unknown variant of simfake 'spiral'", "box, cloth"]),
    (["simfake", "--frames", "2", "--set", "zz=1"], ["unknown axis of simfake 'zz'", "n, fail_at, interrupt, grid"]),
    (["simfake", "--frames", "2", "--set", "n=1,2"], ["one value per axis"]),
    (["simfake", "--frames", "2", "--set", "n=0"], ["axis n=0 out of range"]),
    (["simfake", "--frames", "2", "--backend", "numpy"], ["unknown kernel backend 'numpy'", "simdev"]),
    (["simfake", "--frames", "2", "--backend", "gone"], ["backend gone is unavailable: no driver here"]),
    (["simfake", "--frames", "2", "--backend", "simdev", "--device", "simdev:nothing"],
     ["unknown device 'simdev:nothing'", "simdev:fake, simdev:other"]),
    (["simfake", "--frames", "2", "--device", "numpy:cpu"], ["unknown device 'numpy:cpu'", "kernel backend"]),
])
def test_bad_input_is_one_line(tmp_path, capsys, args, needles):
    code, stdout, stderr = run(capsys, *args, "--out", str(tmp_path / "out"))
    one_line_error(code, stderr, *needles)
    assert not list(tmp_path.glob("out/*.png"))


def test_an_unwritable_out_is_one_line(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    for out in (blocker, blocker / "below"):  # root-proof: no chmod
        code, _, stderr = run(capsys, "simfake", "--frames", "2", "--out", str(out), "--backend", "simdev")
        one_line_error(code, stderr, f"--out {out}: cannot write there")


def test_no_kernel_backend_is_one_line(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(backends, "KERNEL_BACKENDS", ["gone"])
    code, _, stderr = run(capsys, "simfake", "--frames", "2", "--out", str(tmp_path))
    one_line_error(code, stderr, "no kernel backend is available here: gone: no driver here")


def test_every_workload_with_a_simulation_is_listed():
    names = simulate.simulation_names()
    assert "simfake" in names and "blur" not in names
    for name in names:
        if name != "simfake":
            assert Path(sys.modules[f"gpgpu.workloads.{name}.simulation"].__file__).name == "simulation.py"


def test_the_strip_section_names_no_workload_or_axis():
    """The simulation section lives in the readout (`gpgpu report --strip DIR`): it keeps the
    readout's rule of naming no workload or axis."""
    from gpgpu.readout.report.simulation import simulation_section

    import ast
    import inspect
    import textwrap

    tree = ast.parse(textwrap.dedent(inspect.getsource(simulation_section)))
    texts = {n.value for n in ast.walk(tree) if isinstance(n, ast.Constant) and isinstance(n.value, str)}
    names = set(workloads.names()) - {SPEC.name}
    axes = {a for name in [*names, workloads.CEILING] for a in workloads.get(name).axes}
    wrong = [(t, w) for t in texts for w in names | axes
             if t == w or f"{w}=" in t or (w in names and w in t.split())]
    assert not wrong
