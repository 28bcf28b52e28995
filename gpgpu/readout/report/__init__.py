"""`gpgpu report`: a stored run as one self-contained HTML file and the same content as Markdown
with PNG plots beside it. Reads the results database only; never measures.

    build_report("reports/results.sqlite", "latest", None)  # -> reports/results-run<id>/
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from gpgpu.errors import GpgpuError
from gpgpu.harness import results
from gpgpu.readout.report import document

HTML_NAME = "report.html"
MARKDOWN_NAME = "report.md"


@dataclass(frozen=True)
class ReportPaths:
    html: Path
    markdown: Path
    images: tuple[Path, ...]


def load_run(db_path: str | Path, run: str) -> dict:
    """RUN as the CLI takes it (latest | id | file.sqlite[#id]), relative to the default database."""
    return results.load(results.parse_run_ref(str(run), db_path))


def default_out_dir(run: dict) -> Path:
    """reports/<database stem>-run<id>: two databases' run 1 do not overwrite each other."""
    return Path("reports") / f"{Path(run['database']).stem}-run{run['id']}"


def build_report(db_path: str | Path, run: str | int = "latest", out_dir: str | Path | None = None,
                 baseline: str | int | None = None, strips: tuple[str | Path, ...] = ()) -> ReportPaths:
    """Write report.html (self-contained), report.md and its PNGs into out_dir; returns their paths.
    `strips`: folders `gpgpu simulate` wrote, each shown as a section with its strip of frames."""
    _require_matplotlib()
    from gpgpu.readout.report import html, markdown, sections, simulation

    folders = [simulation.load_folder(folder) for folder in strips]  # a bad folder fails before any file
    current = load_run(db_path, str(run))
    base = load_run(db_path, str(baseline)) if baseline is not None else None
    out = Path(out_dir) if out_dir is not None else default_out_dir(current)
    doc = sections.build(current, base)
    for i, (meta, png) in enumerate(folders, 1):
        name = f"simulation-{i}-{document.slug(meta.get('workload', 'run'))}.png"
        doc.sections.append(simulation.simulation_section(meta, png, name))
    try:
        out.mkdir(parents=True, exist_ok=True)
        images = []
        for figure in doc.figures():
            path = out / figure.name
            path.write_bytes(figure.png)
            images.append(path)
        (out / HTML_NAME).write_text(html.render(doc), encoding="utf-8")
        (out / MARKDOWN_NAME).write_text(markdown.render(doc), encoding="utf-8")
    except OSError as exc:
        raise GpgpuError(f"cannot write the report to {out}: {exc.strerror or exc}") from None
    return ReportPaths(out / HTML_NAME, out / MARKDOWN_NAME, tuple(images))


def _require_matplotlib() -> None:
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        raise GpgpuError("gpgpu report needs matplotlib: pip install -e '.[report]'") from None
