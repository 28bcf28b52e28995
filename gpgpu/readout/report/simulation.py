"""A `gpgpu simulate` folder as a report section: the strip of frames, what ran and its wall
times, read from the folder's simulate.json and strip.png alone (`gpgpu report RUN --strip DIR`
adds one section per folder; `gpgpu simulate` writes the same section as its own page)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from gpgpu.errors import GpgpuError
from gpgpu.readout.report.document import Figure, Section, Table, Text

META_NAME, STRIP_NAME = "simulate.json", "strip.png"


def load_folder(folder: str | Path) -> tuple[dict[str, Any], bytes | None]:
    """simulate.json and strip.png of a folder `gpgpu simulate` wrote, or a one-line error."""
    folder = Path(folder)
    meta_path = folder / META_NAME
    try:
        meta = json.loads(meta_path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise GpgpuError(f"--strip {folder}: no {META_NAME} there (a folder `gpgpu simulate --out` wrote)") from None
    except (OSError, ValueError) as exc:
        raise GpgpuError(f"--strip {folder}: cannot read {META_NAME}: {exc}") from None
    strip = folder / STRIP_NAME
    return meta, strip.read_bytes() if (meta.get("files") or {}).get("strip") and strip.exists() else None


def simulation_section(meta: dict[str, Any], strip_png: bytes | None, figure_name: str = STRIP_NAME) -> Section:
    """The run as a report section: the strip (a Figure), what ran and the timings (Tables)."""
    title = f"Simulation: {meta['workload']}/{meta['variant']} on {meta['device']}"
    section = Section(title)
    strip = (meta.get("files") or {}).get("strip")
    if strip_png and strip:
        frames = ", ".join(str(i) for i in strip["frames"])
        section.add(Figure(figure_name, strip_png,
                           f"frames {frames} of {meta['frames_written']} ({meta['steps_per_frame']} steps a frame; "
                           f"frame 0 the initial state)"))
    else:
        section.add(Text("no frame was written", note=True))
    if meta.get("status") != "complete":
        section.add(Text(f"{meta.get('status')}: {meta.get('error')}", note=True))
    params = " ".join(f"{k}={v}" for k, v in meta.get("params", {}).items())
    rows = [["simulation", meta.get("simulation")], ["params", meta.get("state") or params], ["seed", meta["seed"]],
            ["device", f"{meta['device']} ({meta.get('device_name')})"],
            ["frames", f"{meta['frames_written']} of {meta['frames']}, {'x'.join(map(str, meta['frame_size']))}"],
            ["points", meta.get("points")], ["triangles", meta.get("triangles")], ["steps", meta.get("steps")],
            ["rendered by", f"{meta['render']['gl_renderer']} ({meta['render']['context']} context)"]]
    section.add(Table(["", "value"], [r for r in rows if r[1] is not None], caption="what ran"))
    ms = [["step (median)", meta.get("wall_s_per_step")], *[[f"{k} (median per frame)", v]
                                                             for k, v in (meta.get("frame_wall_s") or {}).items()]]
    section.add(Table(["wall time", "ms"], [[k, f"{v * 1e3:.4g}"] for k, v in ms if v is not None],
                      caption="wall clock (a step includes the device synchronize after each frame's steps)",
                      numeric=(1,)))
    return section
