"""`gpgpu simulate WORKLOAD --frames N --out DIR`: step a simulation workload on a device and render
each frame with OpenGL (gpgpu/commands/render_points.py): DIR/frame_0000.png ... (frame i shows
the state after i x steps-per-frame steps; frame 0 the initial state), DIR/strip.png (up to
8 evenly spaced frames, downscaled, side by side), DIR/simulate.json (what ran, where, with which
parameters and seed, and the wall time per step) and DIR/simulate.html + simulate.md (the strip
with its parameters and timings, rendered by the report's own writers).

A workload has a simulation when gpgpu/workloads/<w>/simulation.py (beside the spec; a plugin
workload: <its package>.simulation) defines

    simulation(device, variant: str, params: dict, seed: int) -> Simulation

where `device` is an opened device of a kernel backend (what the harness hands a workload's setup)
and the Simulation has `.step()` (one step on the device; may only enqueue: the command calls
device.synchronize() before reading the clock), `.positions() -> (n, 3) float32`, `.bounds ->
(lo (3,), hi (3,))` (the world box the fixed camera frames; read once, y is up), `.radius -> float`
(world units), `.name -> str`; optionally `.triangles() -> (m, 3) uint32` (indices into
positions, read once: the topology is fixed; the frame is then a shaded two-sided mesh, not
particles) and `.close()` (release device memory; called before the device is closed).
`params` are the variant's axes at their first default, with `--set axis=value` (any axis the spec
declares, parsed by it) on top. simulation.py must import cheaply (the command imports every
workload's to list them): import backend modules inside simulation(). A GLSL simulation may rely on
its device's context being current: the renderer gives it back after every frame.

Every frame is written as soon as it is rendered (to a temporary name, then renamed), so frames
already written survive a later failure; the strip and simulate.json are written in every case,
saying how the run ended.
"""

from __future__ import annotations

import datetime
import importlib
import json
import math
import os
import re
import statistics
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from types import ModuleType
from typing import Any, TextIO

import numpy as np

from gpgpu import backends, workloads
from gpgpu.errors import BadInput, GpgpuError, Skip
from gpgpu.harness.matrix import matches
from gpgpu.readout.report.simulation import META_NAME, STRIP_NAME
from gpgpu.workloads.axes import format_state, parse_set_option

MAX_STRIP_FRAMES = 8
THUMB_MAX_W, THUMB_MAX_H, STRIP_GAP = 240, 180, 4  # a strip frame fits 240 x 180; 4 px between frames
MIN_SIDE, MAX_SIDE = 16, 8192
DEFAULT_SIZE = "640x480"
DEFAULT_SEED = 1234
FRAME_NAME = "frame_{:04d}.png"
FRAME_PATTERN = re.compile(r"^frame_(\d{4,})\.png$")
HTML_NAME, MARKDOWN_NAME = "simulate.html", "simulate.md"
CONTEXTS = ("auto", "shared", "own")


# ---- what can be simulated ------------------------------------------------------------------
def _package(name: str) -> str:
    spec = workloads.get(name)
    return spec.package if spec.package is not None else type(spec).__module__


def simulation_module(name: str) -> ModuleType | None:
    """The workload's simulation module, or None when it has none (that very module missing). Any
    other import failure is an error that names the module."""
    module = f"{_package(name)}.simulation"
    try:
        found = importlib.import_module(module)
    except ModuleNotFoundError as exc:
        if exc.name == module:
            return None
        raise GpgpuError(f"{module} cannot be imported: {type(exc).__name__}: {exc}") from None
    except Exception as exc:
        raise GpgpuError(f"{module} cannot be imported: {type(exc).__name__}: {exc}") from None
    if not callable(getattr(found, "simulation", None)):
        raise GpgpuError(f"{module} defines no simulation(device, variant, params, seed)")
    return found


def simulation_names() -> list[str]:
    """The workloads that have a simulation (a broken simulation module is left out here; naming
    it says why)."""
    out = []
    for name in workloads.names():
        try:
            if simulation_module(name) is not None:
                out.append(name)
        except GpgpuError:
            pass
    return out


def find_simulation(name: str) -> ModuleType:
    valid = simulation_names()
    valid_text = ", ".join(valid) if valid else "(none: no workload has a simulation.py yet)"
    if name not in workloads.names():
        raise BadInput("simulation workload", name, valid_text)
    module = simulation_module(name)
    if module is None:
        raise GpgpuError(f"workload {name} has no simulation ({_package(name)}.simulation); valid: {valid_text}")
    return module


# ---- arguments ------------------------------------------------------------------------------
def parse_size(text: str) -> tuple[int, int]:
    match = re.fullmatch(r"\s*(\d+)\s*[xX]\s*(\d+)\s*", str(text))
    if match:
        w, h = int(match.group(1)), int(match.group(2))
        if MIN_SIDE <= w <= MAX_SIDE and MIN_SIDE <= h <= MAX_SIDE:
            return w, h
    raise GpgpuError(f"--size takes WIDTHxHEIGHT with sides {MIN_SIDE}..{MAX_SIDE} (e.g. {DEFAULT_SIZE}), "
                     f"got {text!r}")


def count_option(flag: str, value: int) -> int:
    if value is None or value < 1:
        raise GpgpuError(f"{flag} takes an integer >= 1, got {value}")
    return int(value)


def default_variant(spec) -> str:
    kernels = [v for v in spec.variants.values() if not v.baseline]
    return (kernels or list(spec.variants.values()))[0].name


def parse_params(spec, variant: str, sets: list[str]) -> dict[str, Any]:
    """The variant's axes at their first default, each `--set axis=value` parsed by its axis (one
    value: a simulation is one state, not a sweep). Any axis the spec declares may be set."""
    params = spec.params_for(variant, {})
    for text in sets:
        name, values = parse_set_option(text)
        if name not in spec.axes:
            raise BadInput(f"axis of {spec.name}", name, list(spec.axes))
        if len(values) != 1:
            raise GpgpuError(f"--set {text}: simulate takes one value per axis (a simulation is one state, "
                             "not a sweep)")
        params[name] = spec.axes[name].parse(values[0])
    return params


def prepare_out(folder: str) -> Path:
    """DIR, made if missing, proven writable by writing (and removing) a probe file."""
    out = Path(folder)
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / f".simulate-probe-{os.getpid()}"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as exc:
        raise GpgpuError(f"--out {folder}: cannot write there: {exc.strerror or exc}") from None
    return out


def open_device(backend: str | None, slug: str | None):
    """The device to simulate on: --device (a slug, or a prefix up to a colon, as `gpgpu run`
    takes it) of --backend (or of the backend the slug names); by default the first device of the
    first available kernel backend. The devices of the backend not chosen are closed."""
    if backend is None and slug is not None:
        backend = slug.split(":", 1)[0]
        if backend not in backends.KERNEL_BACKENDS:
            raise BadInput("device", slug, f"a device of a kernel backend ({', '.join(backends.KERNEL_BACKENDS)})")
    if backend is not None:
        if backend not in backends.KERNEL_BACKENDS:
            raise BadInput("kernel backend", backend, list(backends.KERNEL_BACKENDS))
        reason = backends.availability(backend)
        if reason:
            raise GpgpuError(f"backend {backend} is unavailable: {reason}")
        candidates = [backend]
    else:
        reasons = {name: backends.availability(name) for name in backends.KERNEL_BACKENDS}
        candidates = [name for name, reason in reasons.items() if reason is None]
        if not candidates:
            raise GpgpuError("no kernel backend is available here: "
                             + "; ".join(f"{name}: {reason}" for name, reason in reasons.items()))
        candidates = candidates[:1]
    name = candidates[0]
    try:
        devices = list(backends.module(name).open_devices())
    except Exception as exc:
        raise GpgpuError(f"backend {name}: devices could not be opened: {type(exc).__name__}: {exc}") from None
    if not devices:
        raise GpgpuError(f"backend {name} lists no device")
    chosen = devices[0] if slug is None else next((d for d in devices if matches(slug, d.info.slug)), None)
    for device in devices:
        if device is not chosen:
            device.close()
    if chosen is None:
        raise BadInput("device", slug, [d.info.slug for d in devices])
    return chosen


# ---- images ---------------------------------------------------------------------------------
class ImageWriter:
    """PNG files through OpenImageIO (gpgpu/workloads/imageio.py), or imageio where OpenImageIO
    is missing (`note` says so). Each file is written under a temporary name and renamed, so a
    frame on disk is always a whole one."""

    def __init__(self) -> None:
        try:
            import OpenImageIO as oiio

            self.library, self.note = f"OpenImageIO {oiio.__version__}", None
            self._oiio = True
        except ImportError:
            import imageio

            self.library = f"imageio {imageio.__version__}"
            self.note = ("OpenImageIO is not installed: PNGs written through imageio "
                         "(pip install 'gpgpu-bench[image]' for OpenImageIO)")
            self._oiio = False

    def read(self, path: Path) -> np.ndarray:
        """A frame written here, as (height, width, 3) uint8."""
        if self._oiio:
            from gpgpu.workloads import imageio as images

            pixels = images.read(path, stored=True).pixels
        else:
            import imageio.v3 as iio

            pixels = iio.imread(path)
        return np.ascontiguousarray(pixels[:, :, :3], np.uint8)

    def write(self, path: Path, pixels: np.ndarray) -> None:
        temporary = path.with_name(f".{path.stem}.partial{path.suffix}")
        try:
            if self._oiio:
                from gpgpu.workloads import imageio as images

                images.write(temporary, images.Picture(np.ascontiguousarray(pixels, np.uint8), ["R", "G", "B"],
                                                       "uint8", -1))
            else:
                import imageio.v3 as iio

                iio.imwrite(temporary, np.ascontiguousarray(pixels, np.uint8), extension=".png")
            os.replace(temporary, path)
        except OSError as exc:
            raise GpgpuError(f"cannot write {path}: {exc.strerror or exc}") from None
        finally:
            if temporary.exists():
                temporary.unlink()


def downscale(pixels: np.ndarray, width: int, height: int) -> np.ndarray:
    """An exact box filter (each output pixel the mean of the input area it covers), uint8 in and out."""
    out = pixels.astype(np.float64)
    for axis, size in ((0, height), (1, width)):
        n = out.shape[axis]
        if n == size:
            continue
        cumulative = np.concatenate([np.zeros_like(np.take(out, [0], axis=axis)), np.cumsum(out, axis=axis)], axis=axis)
        edges = np.linspace(0.0, n, size + 1)
        at = np.array([np.interp(edges, np.arange(n + 1), line) for line in np.moveaxis(cumulative, axis, -1)
                       .reshape(-1, n + 1)])
        means = np.diff(at, axis=1) / (n / size)
        shape = list(np.moveaxis(cumulative, axis, -1).shape[:-1]) + [size]
        out = np.moveaxis(means.reshape(shape), -1, axis)
    return np.clip(np.rint(out), 0, 255).astype(np.uint8)


def thumb_size(width: int, height: int) -> tuple[int, int]:
    scale = min(1.0, THUMB_MAX_W / width, THUMB_MAX_H / height)
    return max(1, round(width * scale)), max(1, round(height * scale))


def strip_frames(frames: int) -> list[int]:
    """Up to MAX_STRIP_FRAMES frame indices, evenly spaced from the first to the last."""
    count = min(MAX_STRIP_FRAMES, frames)
    return sorted({round(i * (frames - 1) / (count - 1)) for i in range(count)}) if count > 1 else [0]


def strip_image(thumbs: list[np.ndarray], background: tuple[float, float, float]) -> np.ndarray:
    th, tw = thumbs[0].shape[:2]
    strip = np.empty((th, len(thumbs) * tw + (len(thumbs) - 1) * STRIP_GAP, 3), np.uint8)
    strip[:] = np.rint(np.array(background) * 255).astype(np.uint8) // 2  # the gaps: darker than the frames
    for i, thumb in enumerate(thumbs):
        strip[:, i * (tw + STRIP_GAP): i * (tw + STRIP_GAP) + tw] = thumb
    return strip


# ---- the run --------------------------------------------------------------------------------
@dataclass
class Recording:
    """What has been produced so far; finish() writes the strip and simulate.json from it."""

    out: Path
    writer: ImageWriter
    meta: dict[str, Any]
    wanted: list[int]  # the frames the strip shows
    frames: list[str] = field(default_factory=list)
    thumbs: dict[int, np.ndarray] = field(default_factory=dict)
    step_s: list[float] = field(default_factory=list)  # per frame interval: wall seconds per step
    positions_s: list[float] = field(default_factory=list)
    render_s: list[float] = field(default_factory=list)
    write_s: list[float] = field(default_factory=list)
    steps: int = 0
    nonfinite: int = 0  # the most non-finite positions of any frame

    def add_frame(self, index: int, pixels: np.ndarray) -> None:
        path = self.out / FRAME_NAME.format(index)
        start = time.perf_counter()
        self.writer.write(path, pixels)
        self.write_s.append(time.perf_counter() - start)
        self.frames.append(path.name)
        if index in self.wanted:
            h, w = pixels.shape[:2]
            self.thumbs[index] = downscale(pixels, *thumb_size(w, h))

    def finish(self, status: str, error: str | None, background) -> dict[str, Any]:
        """Write the strip (of the frames written) and simulate.json; returns the metadata. A run
        that ended early shows frames evenly spaced over those it wrote (read back from disk)."""
        shown = strip_frames(len(self.frames)) if self.frames else []
        for index in shown:
            if index not in self.thumbs:
                try:
                    pixels = self.writer.read(self.out / self.frames[index])
                except Exception:  # a frame that cannot be read back is left out of the strip
                    continue
                self.thumbs[index] = downscale(pixels, *thumb_size(pixels.shape[1], pixels.shape[0]))
        shown = [i for i in shown if i in self.thumbs]
        strip = None
        if shown:
            image = strip_image([self.thumbs[i] for i in shown], background)
            self.writer.write(self.out / STRIP_NAME, image)
            strip = {"file": STRIP_NAME, "frames": shown, "pixels": [image.shape[1], image.shape[0]]}
        self.meta.update(
            status=status, error=error, frames_written=len(self.frames), steps=self.steps,
            wall_s_per_step=statistics.median(self.step_s) if self.step_s else None,
            step_wall_s=self.step_s,
            frame_wall_s={"positions": _median(self.positions_s), "render": _median(self.render_s),
                          "write": _median(self.write_s)},
            nonfinite_positions=self.nonfinite, files={"frames": self.frames, "strip": strip})
        path = self.out / META_NAME
        temporary = path.with_name(f".{path.name}.partial")
        try:
            temporary.write_text(json.dumps(self.meta, indent=1, default=_plain) + "\n", encoding="utf-8")
            os.replace(temporary, path)
        except OSError as exc:
            raise GpgpuError(f"cannot write {path}: {exc.strerror or exc}") from None
        return self.meta


def _median(values: list[float]) -> float | None:
    return statistics.median(values) if values else None


def _plain(value: Any) -> Any:
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    return str(value)


def _vector(value: Any, what: str) -> list[float]:
    array = np.asarray(value, np.float64).reshape(-1)
    if array.shape != (3,):
        raise GpgpuError(f"the simulation's {what} must hold 3 numbers, got {array.size}")
    return array.tolist()


def _positions(sim) -> np.ndarray:
    positions = np.asarray(sim.positions())
    if positions.ndim != 2 or positions.shape[1] != 3:
        raise GpgpuError(f"positions() must return an (n, 3) array, got shape {positions.shape}")
    return positions.astype(np.float32, copy=False)


def _describe_failure(exc: BaseException) -> str:
    """One line: a GpgpuError's message, else the exception's type and first line."""
    lines = str(exc).strip().splitlines()
    first = lines[0] if lines else ""
    if isinstance(exc, GpgpuError):
        return first or type(exc).__name__
    return f"{type(exc).__name__}: {first}" if first else type(exc).__name__


def render_context(mode: str, device) -> Any:
    """The moderngl context the renderer shares, or None for one of its own: `auto` shares a GLSL
    device's context (one context, no switching), `own` never does, `shared` must."""
    ctx = getattr(device, "ctx", None) if device.info.backend == "glsl" else None
    if mode == "shared" and ctx is None:
        raise GpgpuError(f"--render-context shared needs a GLSL device; {device.info.slug} has no GL context")
    return ctx if mode in ("auto", "shared") else None


def main(args, argv: list[str], out: TextIO = sys.stdout, err: TextIO = sys.stderr) -> int:
    from gpgpu.commands import render_points

    # every argument is checked before a device or a context is opened
    frames = count_option("--frames", args.frames)
    per_frame = count_option("--steps-per-frame", args.steps_per_frame)
    width, height = parse_size(args.size)
    if args.render_context not in CONTEXTS:
        raise BadInput("--render-context", args.render_context, list(CONTEXTS))
    module = find_simulation(args.workload)
    spec = workloads.get(args.workload)
    variant = args.variant or default_variant(spec)
    spec.variant(variant)
    params = parse_params(spec, variant, args.set)
    seed = DEFAULT_SEED if args.seed is None else int(args.seed)
    folder = prepare_out(args.out)
    writer = ImageWriter()
    if writer.note:
        print(f"gpgpu: {writer.note}", file=err)

    device = open_device(args.backend, args.device)
    renderer = sim = None
    try:
        try:
            renderer = render_points.Renderer(width, height, ctx=render_context(args.render_context, device))
        except GpgpuError:
            raise
        except Exception as exc:  # a driver that cannot build the renderer's shaders or framebuffers
            raise GpgpuError(f"cannot render frames: {_describe_failure(exc)}") from None
        try:
            sim = module.simulation(device, variant, dict(params), seed)
        except Skip as exc:
            raise GpgpuError(f"{spec.name}/{variant} cannot run on {device.info.slug}: {exc.reason}") from None
        except GpgpuError:
            raise
        except Exception as exc:
            raise GpgpuError(f"{spec.name}/{variant} could not start on {device.info.slug}: "
                             f"{_describe_failure(exc)}") from None
        return _record(sim, device, renderer, writer, folder, frames, per_frame, argv,
                       {"workload": spec.name, "variant": variant, "params": params, "seed": seed,
                        "state": format_state(spec.axes, params)}, out, err)
    finally:
        try:
            if sim is not None and callable(getattr(sim, "close", None)):
                sim.close()
        finally:
            try:
                if renderer is not None:
                    renderer.close()
            finally:
                device.close()


def _record(sim, device, renderer, writer: ImageWriter, folder: Path, frames: int, per_frame: int,
            argv: list[str], what: dict[str, Any], out: TextIO, err: TextIO) -> int:
    from gpgpu.commands import render_points

    try:
        lo, hi = (_vector(v, "bounds") for v in sim.bounds)
        radius = float(sim.radius)
        name = str(sim.name)
    except GpgpuError:
        raise
    except Exception as exc:
        raise GpgpuError(f"the simulation of {what['workload']} does not keep the interface (.bounds = (lo, hi), "
                         f".radius, .name): {_describe_failure(exc)}") from None
    if not (math.isfinite(radius) and radius > 0):
        raise GpgpuError(f"the simulation's radius must be a positive number, got {sim.radius!r}")
    camera = render_points.Camera.framing(lo, hi, radius, renderer.width, renderer.height)
    has_mesh = callable(getattr(sim, "triangles", None))
    meta = {**what, "simulation": name, "device": device.info.slug, "device_name": device.info.name,
            "backend": device.info.backend, "frames": frames, "steps_per_frame": per_frame,
            "frame_size": [renderer.width, renderer.height], "particle_radius": radius, "bounds": [lo, hi],
            "render": {"kind": "mesh" if has_mesh else "particles", "gl_renderer": renderer.renderer,
                       "context": "shared with the device" if renderer.shared else "its own",
                       "samples": renderer.samples},
            "image_writer": writer.library, "command": ["gpgpu", *argv],
            "created": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds")}
    rec = Recording(folder, writer, meta, strip_frames(frames))
    triangles = None
    status, error, failure = "complete", None, None
    doing = "starting"
    try:
        for index in range(frames):
            if index:
                start = time.perf_counter()
                for _ in range(per_frame):
                    doing = f"step {rec.steps + 1} (towards frame {index})"
                    sim.step()
                    rec.steps += 1
                doing = f"device.synchronize() after step {rec.steps}"
                device.synchronize()
                rec.step_s.append((time.perf_counter() - start) / per_frame)
            doing = f"reading the positions of frame {index}"
            start = time.perf_counter()
            positions = _positions(sim)
            if has_mesh and triangles is None:
                doing = "reading the triangles"
                triangles = np.asarray(sim.triangles()).astype(np.uint32).reshape(-1, 3)
                meta["triangles"] = len(triangles)
            meta["points"] = len(positions)
            rec.nonfinite = max(rec.nonfinite, int(np.count_nonzero(~np.all(np.isfinite(positions), axis=1))))
            rec.positions_s.append(time.perf_counter() - start)
            doing = f"rendering frame {index}"
            start = time.perf_counter()
            pixels = renderer.render(camera, positions, radius, triangles, (lo, hi))
            rec.render_s.append(time.perf_counter() - start)
            doing = f"writing frame {index}"
            rec.add_frame(index, pixels)
    except KeyboardInterrupt:
        _write_page(folder, rec.finish("interrupted", f"interrupted at {doing}", render_points.BACKGROUND))
        print(f"gpgpu: interrupted at {doing}; {_kept(rec, folder)}", file=err)
        return 130
    except Exception as exc:
        status, error, failure = "failed", f"{doing}: {_describe_failure(exc)}", exc
    meta = rec.finish(status, error, render_points.BACKGROUND)
    _write_page(folder, meta)
    if failure is not None:
        print(f"gpgpu: error: {meta['workload']}/{meta['variant']} on {meta['device']} failed at {error}; "
              f"{_kept(rec, folder)}", file=err)
        return 1
    _print_summary(rec, folder, meta, out, err)
    return 0


def _kept(rec: Recording, folder: Path) -> str:
    if not rec.frames:
        return f"no frame was written ({folder / META_NAME} says what ran)"
    files = rec.frames[0] if len(rec.frames) == 1 else f"{rec.frames[0]}..{rec.frames[-1]}"
    return (f"{len(rec.frames)} frame{'s' if len(rec.frames) > 1 else ''} kept in {folder} ({files}, "
            f"{STRIP_NAME}, {META_NAME})")


def _print_summary(rec: Recording, folder: Path, meta: dict[str, Any], out: TextIO, err: TextIO) -> None:
    per_step = meta["wall_s_per_step"]
    timing = f", {per_step * 1e3:.3g} ms/step (wall, median)" if per_step is not None else ""
    things = f"{meta.get('triangles')} triangles over {meta['points']} points" if meta.get("triangles") is not None \
        else f"{meta['points']} points"
    first, last = folder / rec.frames[0], folder / rec.frames[-1]
    span = f"{first} .. {last}" if len(rec.frames) > 1 else f"{first}"
    print(f"{span}: {len(rec.frames)} frames {meta['frame_size'][0]}x{meta['frame_size'][1]}, {things}; "
          f"{meta['workload']}/{meta['variant']} {meta['state']} on {meta['device']}, seed {meta['seed']}, "
          f"{meta['steps_per_frame']} steps/frame{timing}", file=out)
    strip = meta["files"]["strip"]
    print(f"{folder / STRIP_NAME}: frames {', '.join(map(str, strip['frames']))} of {len(rec.frames)}, "
          f"{strip['pixels'][0]}x{strip['pixels'][1]}", file=out)
    print(f"{folder / META_NAME}: workload, variant, device, params, seed, frames, steps/frame, wall time per step",
          file=out)
    print(f"{folder / HTML_NAME}, {folder / MARKDOWN_NAME}: the strip with its parameters (the report's format)",
          file=out)
    if meta["nonfinite_positions"]:
        print(f"gpgpu: warning: up to {meta['nonfinite_positions']} positions per frame were not finite "
              "(left out of the frames)", file=err)
    stale = sorted(p.name for p in folder.iterdir()
                   if FRAME_PATTERN.match(p.name) and int(FRAME_PATTERN.match(p.name).group(1)) >= len(rec.frames))
    if stale:
        print(f"gpgpu: note: {folder} also holds {len(stale)} older frames ({stale[0]}..{stale[-1]}) that this "
              "run did not write", file=err)


def _write_page(folder: Path, meta: dict[str, Any]) -> None:
    """simulate.html (self-contained) and simulate.md beside strip.png, by the report's writers."""
    from gpgpu.readout.report import html, markdown
    from gpgpu.readout.report.document import Document
    from gpgpu.readout.report.simulation import simulation_section

    strip = folder / STRIP_NAME
    png = strip.read_bytes() if meta["files"]["strip"] and strip.exists() else None
    doc = Document(f"gpgpu simulate: {meta['workload']}/{meta['variant']}", [simulation_section(meta, png)])
    try:
        (folder / HTML_NAME).write_text(html.render(doc), encoding="utf-8")
        (folder / MARKDOWN_NAME).write_text(markdown.render(doc), encoding="utf-8")
    except OSError as exc:
        raise GpgpuError(f"cannot write {folder / HTML_NAME}: {exc.strerror or exc}") from None
