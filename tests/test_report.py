"""`gpgpu report`: the data behind each section, the plots, and the real thing: a small run
measured here, reported, and opened in headless Chromium (every image decodes, no console error).

The browser is Debian's chromium + chromium-driver (README set-up). Without them this test fails
and says what to install; GPGPU_NO_BROWSER=1 is the one explicit way to skip the browser part."""

from __future__ import annotations

import io
import json
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from gpgpu import backends
from gpgpu.harness.results import Results, load, parse_run_ref
from gpgpu.readout.report import build_report, data, plots
from gpgpu.readout.report.sections import num
from gpgpu.workloads.spec import Cell

ROOT = Path(__file__).resolve().parent.parent
REFERENCE = ROOT / "reports" / "reference" / "cpu-2core" / "quick.sqlite"
CHROMIUM = Path("/usr/bin/chromium")
CHROMEDRIVER = Path("/usr/bin/chromedriver")
INSTALL = "apt-get update && apt-get install -y chromium chromium-driver"

# A tiny matrix: a local_size sweep (an occupancy curve), a host_memory strategy CPU devices skip,
# and two blur radii (the pictures); short budgets keep the run to seconds.
TINY_MATRIX = """
[measure]
budget_s = 0.02
min_samples = 3
noise_target = 0.05
warmup = 1
timeout_s = 60
end_to_end_budget_s = 0.02

[[reduce]]
variants = ["coarsened", "library"]
n = ["2^14"]
op = ["sum"]
local_size = [32, 64, 128]
items_per_thread = [16]
host_memory = ["copy", "pinned"]

[[blur]]
variants = ["separable-local", "library"]
size = ["2^7"]
radius = [1, 4]
"""


def gpgpu(*args: str, timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "gpgpu", *args], check=False, cwd=ROOT, capture_output=True,
                          text=True, timeout=timeout)


# ---- synthetic cells for the data tests ---------------------------------------------------------
def cell(device="opencl:pocl:cpu", variant="coarsened", workload="reduce", status="verified", median_s=1e-3,
         bytes_read=4_000_000, bytes_written=4, flops=1_000_000, kind="read", occupancy=None, reason="",
         detail=None, **params):
    params = {"n": 2**20, "op": "sum", **params}
    gbps = (bytes_read + bytes_written) / median_s / 1e9 if status == "verified" else None
    gflops = flops / median_s / 1e9 if status == "verified" and flops else None
    key = f"{workload}/{variant} {device} " + " ".join(f"{k}={v}" for k, v in params.items())
    return {"key": key, "workload": workload, "variant": variant, "backend": device.split(":")[0],
            "device": device, "params": params, "status": status, "reason": reason,
            "median_s": median_s if status == "verified" else None, "bytes_read": bytes_read,
            "bytes_written": bytes_written, "flops": flops, "traffic_kind": kind, "gbps": gbps, "gflops": gflops,
            "e2e_median_s": None, "detail": detail or {"occupancy": occupancy or {}}}


def ceiling(device, kind, rate):
    """A verified ceiling cell whose rate (GB/s, or GFLOP/s for fma) is `rate`."""
    moved = 1_000_000_000
    if kind == "fma":
        return cell(device, kind, "ceiling", median_s=1.0, bytes_read=4, bytes_written=0,
                    flops=int(rate * 1e9), kind="fma")
    return cell(device, kind, "ceiling", median_s=moved / rate / 1e9, bytes_read=moved, bytes_written=0,
                flops=0, kind=kind)


def run_of(cells, devices):
    return {"id": 1, "status": "complete", "database": "x.sqlite", "started": "t0", "finished": "t1",
            "command": "gpgpu run", "seed": 1, "matrix": {"source": "m.toml"}, "provenance": {},
            "devices": {slug: {"slug": slug, "backend": slug.split(":")[0], "hardware": hw}
                        for slug, hw in devices.items()},
            "cells": cells}


# ---- data ---------------------------------------------------------------------------------------
def test_roofline_places_a_cell_at_its_intensity_and_achieved_gflops_under_its_roof():
    # 1 GFLOP over 3 + 1 GB in 0.5 s: intensity 0.25 flop/byte, 2 GFLOP/s; copy roof 40 GB/s x 0.25 = 10
    placed = cell(median_s=0.5, bytes_read=3_000_000_000, bytes_written=1_000_000_000, flops=1_000_000_000,
                  kind="copy")
    run = run_of([placed, ceiling("opencl:pocl:cpu", "read", 80.0), ceiling("opencl:pocl:cpu", "copy", 40.0),
                  ceiling("opencl:pocl:cpu", "fma", 100.0)], {"opencl:pocl:cpu": "cpu:box"})
    [line] = data.rooflines(run)
    [point] = line.points
    assert point.intensity == pytest.approx(0.25)
    assert point.gflops == pytest.approx(2.0)
    assert point.roof == pytest.approx(10.0)
    [roof] = line.roofs
    assert (roof.read, roof.copy, roof.fma) == pytest.approx((80.0, 40.0, 100.0))
    assert roof.attainable(10.0, "read") == pytest.approx(100.0)  # past the ridge: the fma roof


def test_backends_of_one_hardware_share_a_roofline_and_other_hardware_gets_its_own():
    devices = {"opencl:nvidia:h100": "gpu:H100", "glsl:nvidia:h100": "gpu:H100", "warp:cpu": "cpu:box"}
    run = run_of([cell("opencl:nvidia:h100"), cell("glsl:nvidia:h100"), cell("warp:cpu"),
                  cell("warp:cpu", flops=0)], devices)
    lines = {line.hardware: line for line in data.rooflines(run)}
    assert set(lines) == {"gpu:H100", "cpu:box"}
    assert {p.backend for p in lines["gpu:H100"].points} == {"opencl", "glsl"}
    assert lines["cpu:box"].unplaced == 1  # no flops, no intensity: counted, not placed
    assert all(p.roof is None for p in lines["gpu:H100"].points)  # no ceilings measured


def test_occupancy_curve_follows_local_size_with_theoretical_occupancy_beside_it():
    cells = [cell(local_size=ls, median_s=t, occupancy={"theoretical_occupancy": occ})
             for ls, t, occ in ((256, 1e-3, 1.0), (64, 2e-3, 0.5), (1024, 1.5e-3, None))]
    cells.append(cell(local_size=64, variant="tree-local"))  # one value only: no curve
    [curve] = data.occupancy_curves(run_of(cells, {"opencl:pocl:cpu": "cpu:box"}))
    assert (curve.variant, curve.axis, curve.unit) == ("coarsened", "local_size", "GB/s")
    [series] = curve.series
    assert series.xs == [64, 256, 1024]
    assert series.rates == pytest.approx([2.000002, 4.000004, 4.000004 * 2 / 3])
    assert series.occupancy == [0.5, 1.0, None]
    assert curve.has_occupancy


def test_backend_comparison_keeps_the_best_cell_per_backend_and_problem():
    cells = [cell("opencl:x:gpu", "tree-local", median_s=2e-3), cell("opencl:x:gpu", "vec4", median_s=1e-3),
             cell("glsl:x:gpu", "vec4", median_s=4e-3), cell("opencl:x:gpu", "vec4", median_s=1e-4, n=2**10)]
    [comp] = data.backend_comparisons(run_of(cells, {"opencl:x:gpu": "gpu:G", "glsl:x:gpu": "gpu:G"}))
    assert comp.backends == ["glsl", "opencl"]
    by_problem = {problem: per for _, problem, per in comp.rows}
    big = by_problem["n=2^20 op=sum"]
    assert big["opencl"]["variant"] == "vec4" and big["glsl"]["variant"] == "vec4"
    assert list(by_problem["n=2^10 op=sum"]) == ["opencl"]


def test_correctness_keeps_error_figures_and_groups_skips_by_reason():
    failed = cell(status="failed", reason="verification failed after timing: drift",
                  detail={"check": {"ok": True, "max_abs_err": 0.0}, "check_after": {
                      "ok": False, "max_abs_err": 0.5, "rel_err": 0.01, "tolerance": 1e-6, "detail": "drift"}})
    skips = [cell(status="skipped", reason="no subgroups", n=n) for n in (2**10, 2**12)]
    skips.append(cell("glsl:m:l", status="skipped", reason="no subgroups"))
    check = data.correctness(run_of([failed, *skips, cell()], {}))
    assert check.total("verified") == 1 and check.total("failed") == 1 and check.total("skipped") == 3
    [bad] = check.failed
    assert bad["error_figures"]["when"] == "after timing" and bad["error_figures"]["max_abs_err"] == 0.5
    assert check.skipped == [("no subgroups", 3, ["glsl:m:l", "opencl:pocl:cpu"])]


def test_baseline_ratio_is_this_run_over_the_baseline_for_shared_keys():
    now = run_of([cell(median_s=2e-3), cell(median_s=1e-3, n=2**10)], {})
    before = run_of([cell(median_s=1e-3), cell(median_s=1e-3, n=2**12)], {})
    ratios, only_here, only_there = data.baseline_ratios(now, before)
    assert [r.ratio for r in ratios] == pytest.approx([2.0])
    assert (only_here, only_there) == (1, 1)


def test_memory_pivot_is_variant_by_access_with_the_best_over_other_axes():
    cells = [cell(variant="coarsened", access="strided", local_size=64, median_s=2e-3),
             cell(variant="coarsened", access="strided", local_size=128, median_s=1e-3),
             cell(variant="coarsened", access="contiguous", local_size=64, median_s=4e-3)]
    [pivot] = data.memory_pivots(run_of(cells, {}))
    assert (pivot.axis, pivot.columns) == ("access", ["contiguous", "strided"])
    [(variant, values)] = pivot.rows
    assert variant == "coarsened" and values == pytest.approx([1.000001, 4.000004])


# ---- plots --------------------------------------------------------------------------------------
def test_roofline_png_is_a_real_image():
    import matplotlib.image

    run = run_of([cell(), ceiling("opencl:pocl:cpu", "read", 20.0), ceiling("opencl:pocl:cpu", "fma", 50.0)],
                 {"opencl:pocl:cpu": "cpu:box"})
    png = plots.roofline_png(data.rooflines(run)[0])
    assert png[:8] == b"\x89PNG\r\n\x1a\n"
    pixels = matplotlib.image.imread(io.BytesIO(png))
    assert pixels.shape[0] > 300 and pixels.shape[1] > 500 and pixels.std() > 0.05  # drawn, not blank


def test_roofline_legend_keys_each_backend_and_workload_once():
    """Cells are keyed by colour (backend) and marker (workload) apart: 3 backends x 4 workloads
    make 7 entries, not 12 (a GPU run of five backends and 14 workloads squashed the axes with 60)."""
    devices = {f"{b}:gpu": "gpu:box" for b in ("opencl", "glsl", "warp")}
    cells = [c for slug in devices for c in (ceiling(slug, "read", 20.0), ceiling(slug, "fma", 50.0))]
    cells += [cell(slug, workload=w, n=2**20 + i) for slug in devices for i, w in
              enumerate(("reduce", "blur", "scan", "sort"))]
    line = data.rooflines(run_of(cells, devices))[0]
    labels = [label for _, label in plots._point_keys(line)]
    assert labels[:3] == ["opencl cells (4)", "glsl cells (4)", "warp cells (4)"]
    assert sorted(labels[3:]) == ["blur (3)", "reduce (3)", "scan (3)", "sort (3)"]
    assert len({plots._marker(line, w) for w in ("reduce", "blur", "scan", "sort")}) == 4


def test_occupancy_png_draws_rates_and_the_theoretical_occupancy_axis():
    import matplotlib.image

    cells = [cell(local_size=ls, median_s=t, occupancy={"theoretical_occupancy": occ})
             for ls, t, occ in ((64, 2e-3, 0.5), (256, 1e-3, 1.0))]
    curves = data.occupancy_curves(run_of(cells, {"opencl:pocl:cpu": "cpu:box"}))
    with_occupancy = matplotlib.image.imread(io.BytesIO(plots.occupancy_png(curves)))
    for c in cells:
        c["detail"]["occupancy"] = {}
    without = matplotlib.image.imread(io.BytesIO(plots.occupancy_png(data.occupancy_curves(run_of(cells, {})))))
    assert with_occupancy.shape == without.shape and with_occupancy.std() > 0.05
    assert (with_occupancy != without).any()  # the occupancy line and its axis were drawn


# ---- the whole report ---------------------------------------------------------------------------
def write_run_without_verified_cells(db: Path) -> None:
    results = Results(db)
    run_id = results.start_run("gpgpu run (test)", 1, {"source": "test"}, {"host": "test", "commit": {"id": "abc"}})
    results.add_device(run_id, {"slug": "opencl:x:cpu", "backend": "opencl", "hardware": "cpu:test",
                                "fingerprint": "f00d", "name": "test cpu"})
    results.add_cell(run_id, Cell("reduce", "subgroup", "opencl:x:cpu", (("n", 1024), ("op", "sum"))),
                     {"status": "skipped", "reason": "test cpu has no cl_khr_subgroups"}, None)
    results.add_cell(run_id, Cell("reduce", "atomic", "opencl:x:cpu", (("n", 1024), ("op", "sum"))),
                     {"status": "failed", "reason": "verification failed before timing: got nan",
                      "check": {"ok": False, "max_abs_err": float("inf"), "rel_err": 1.0, "tolerance": 1e-5,
                                "detail": "got nan"}}, None)
    results.finish_run(run_id, "complete")
    results.close()


def test_a_run_without_verified_cells_still_reports(tmp_path):
    db = tmp_path / "empty.sqlite"
    write_run_without_verified_cells(db)
    paths = build_report(db, "latest", tmp_path / "out")
    html = paths.html.read_text()
    md = paths.markdown.read_text()
    assert "no verified cells" in html and "no verified cells" in md
    assert "test cpu has no cl_khr_subgroups" in html and "got nan" in md
    assert paths.images == ()


def assert_self_contained(html: str, md: str, out: Path) -> None:
    """Only data: URIs and in-page anchors in the HTML; every PNG the Markdown names exists."""
    refs = re.findall(r'(?:src|href)="([^"]*)"', html)
    assert refs and all(r.startswith(("data:", "#")) for r in refs), [r for r in refs if not r.startswith("data:")]
    assert "<script" not in html and "stylesheet" not in html
    names = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", md)
    assert names and all((out / n).is_file() for n in names)


def test_reference_run_reports_rooflines_with_roofs(tmp_path):
    paths = build_report(REFERENCE, str(REFERENCE), tmp_path)
    html, md = paths.html.read_text(), paths.markdown.read_text()
    assert_self_contained(html, md, tmp_path)
    assert "opencl read roof" not in md  # legend text lives in the PNG, the table in both
    run = load(parse_run_ref(str(REFERENCE)))
    roofs = [r for line in data.rooflines(run) for r in line.roofs if r.device == "opencl:pocl:cpu-rocketlake"]
    assert roofs and all((roofs[0].read, roofs[0].copy, roofs[0].fma))  # the reference run measured all three
    r = roofs[0]
    assert f"| opencl | opencl:pocl:cpu-rocketlake | {num(r.read)} | {num(r.copy)} | {num(r.fma)} |" in md
    assert "roofline-cpu-vm.png" in md and "blur.png" in md
    assert "Provenance" in html and run["provenance"]["commit"]["id"] in html


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory) -> Path:
    """A real run measured now: numpy and, where OpenCL is available, its first device (PoCL here)."""
    where = tmp_path_factory.mktemp("tiny")
    (where / "tiny.toml").write_text(TINY_MATRIX)
    db = where / "tiny.sqlite"
    selected = ["--backend", "numpy"]
    if backends.availability("opencl") is None:
        selected += ["--backend", "opencl"]
    result = gpgpu("run", "--matrix", str(where / "tiny.toml"), "--no-ceilings", "--db", str(db), *selected,
                   timeout=300)
    assert result.returncode == 0, result.stderr
    return db


def test_report_command_writes_html_markdown_and_pngs(tiny_run, tmp_path):
    result = gpgpu("report", "latest", "--db", str(tiny_run), "--baseline", f"{tiny_run}#1", "--out", str(tmp_path))
    assert result.returncode == 0, result.stderr
    html, md = (tmp_path / "report.html").read_text(), (tmp_path / "report.md").read_text()
    assert_self_contained(html, md, tmp_path)
    for heading in ("Rooflines", "Occupancy", "Backend comparison", "Memory strategies", "Correctness",
                    "Blur pictures", "Against baseline run 1", "Provenance"):
        assert f"## {heading}" in md, heading
    assert "No ceilings in this run" in md  # measured with --no-ceilings: said, not hidden
    assert "host\\_memory=pinned" in md  # the CPU devices' skip reasons, grouped
    if backends.availability("opencl") is None:
        assert "reduce vs local\\_size" in md  # the local_size sweep became an occupancy curve


@pytest.mark.parametrize("args, message", [
    (["report", "nowhere.sqlite"], "no results database at nowhere.sqlite"),
    (["report", "garbage"], "RUN must be latest, latest:KIND (KIND: run, import or verify), a run id, or file.sqlite[#id]"),
])
def test_report_bad_input_is_one_line(args, message):
    result = gpgpu(*args)
    assert result.returncode == 2
    lines = [ln for ln in result.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and message in lines[0], result.stderr


def test_report_unknown_run_id_names_the_runs(tiny_run):
    result = gpgpu("report", "99", "--db", str(tiny_run))
    assert result.returncode == 2 and result.stderr.strip() == f"gpgpu: error: no run 99 in {tiny_run}; runs: 1"


# ---- in a real browser --------------------------------------------------------------------------
@pytest.fixture(scope="module")
def browser():
    if os.environ.get("GPGPU_NO_BROWSER") == "1":
        pytest.skip("GPGPU_NO_BROWSER=1: the browser check was turned off explicitly")
    missing = [str(p) for p in (CHROMIUM, CHROMEDRIVER) if not p.exists()]
    if missing:
        pytest.fail(f"{', '.join(missing)} missing: run the README's system-package install ({INSTALL}, as root)")
    try:
        from selenium import webdriver
        from selenium.webdriver.chrome.service import Service
    except ImportError:
        pytest.fail("selenium is not installed: run the README's pip install -e '.[all]' (extra `report`)")
    options = webdriver.ChromeOptions()
    options.binary_location = str(CHROMIUM)  # with both paths given, selenium-manager downloads nothing
    for flag in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage"):
        options.add_argument(flag)
    options.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    driver = webdriver.Chrome(service=Service(executable_path=str(CHROMEDRIVER)), options=options)
    yield driver
    driver.quit()


def page_problems(driver, path: Path) -> tuple[int, list[str]]:
    """Open a page; return how many images it has and what went wrong (undecoded images, SEVERE console)."""
    driver.get_log("browser")  # drop what earlier pages logged
    driver.get(path.resolve().as_uri())
    driver.execute_script("return document.readyState")
    images = driver.execute_script(
        "return Array.from(document.images).map(i => [i.alt, i.complete, i.naturalWidth, i.naturalHeight])")
    problems = [f"image not decoded: {alt!r}" for alt, complete, w, h in images if not (complete and w > 0 and h > 0)]
    problems += [f"console: {e['message']}" for e in driver.get_log("browser") if e["level"] == "SEVERE"]
    return len(images), problems


def test_the_check_catches_a_broken_image(browser, tmp_path):
    # the browser test must be able to fail: a missing PNG is an undecoded image and a SEVERE entry
    page = tmp_path / "broken.html"
    page.write_text('<!DOCTYPE html><html><head><link rel="icon" href="data:,"></head>'
                    '<body><img src="missing.png" alt="gone"></body></html>')
    count, problems = page_problems(browser, page)
    assert count == 1
    assert any("not decoded: 'gone'" in p for p in problems) and any(p.startswith("console:") for p in problems)


def test_report_opens_in_chromium_with_every_image_decoded(browser, tiny_run, tmp_path):
    paths = build_report(tiny_run, "latest", tmp_path, baseline="1")
    count, problems = page_problems(browser, paths.html)
    assert count == len(paths.images) >= 3  # roofline, backend comparison, blur pictures at least
    assert problems == []
    title = browser.find_element("tag name", "h1").text
    assert title.startswith("gpgpu report: run 1")


def test_reference_report_opens_in_chromium(browser, tmp_path):
    paths = build_report(REFERENCE, str(REFERENCE), tmp_path)
    count, problems = page_problems(browser, paths.html)
    assert count == len(paths.images) >= 4 and problems == []


def test_report_without_verified_cells_opens_in_chromium(browser, tmp_path):
    db = tmp_path / "empty.sqlite"
    write_run_without_verified_cells(db)
    paths = build_report(db, "latest", tmp_path / "out")
    count, problems = page_problems(browser, paths.html)
    assert count == 0 and problems == []
    assert "no verified cells" in browser.find_element("tag name", "body").text


def write_simulation_folder(folder: Path) -> bytes:
    """What `gpgpu simulate --out folder` leaves: simulate.json and strip.png."""
    import imageio.v3 as iio

    folder.mkdir()
    pixels = np.zeros((18, 48, 3), np.uint8)
    pixels[:, 24:] = 200
    iio.imwrite(folder / "strip.png", pixels)
    meta = {"workload": "particles", "variant": "sorted-grid", "device": "opencl:pocl:cpu", "device_name": "cpu",
            "simulation": "particles in a box", "params": {"n": 4096}, "seed": 1, "frames": 3, "frames_written": 3,
            "frame_size": [64, 48], "steps_per_frame": 2, "steps": 4, "points": 4096, "status": "complete",
            "error": None, "render": {"gl_renderer": "llvmpipe", "context": "own"}, "wall_s_per_step": 0.002,
            "files": {"strip": {"file": "strip.png", "frames": [0, 1, 2]}}}
    (folder / "simulate.json").write_text(json.dumps(meta))
    return (folder / "strip.png").read_bytes()


def test_report_shows_the_strips_of_simulate_folders(tiny_run, tmp_path):
    png = write_simulation_folder(tmp_path / "sim")
    out = tmp_path / "report"
    result = gpgpu("report", "latest", "--db", str(tiny_run), "--out", str(out), "--strip", str(tmp_path / "sim"))
    assert result.returncode == 0, result.stderr
    md = (out / "report.md").read_text()
    assert "## Simulation: particles/sorted-grid on opencl:pocl:cpu" in md
    assert "frames 0, 1, 2 of 3 (2 steps a frame" in md
    assert (out / "simulation-1-particles.png").read_bytes() == png
    assert_self_contained((out / "report.html").read_text(), md, out)


def test_report_strip_of_a_folder_simulate_did_not_write_is_one_line(tiny_run, tmp_path):
    result = gpgpu("report", "latest", "--db", str(tiny_run), "--out", str(tmp_path / "r"), "--strip", str(tmp_path))
    lines = [ln for ln in result.stderr.splitlines() if ln.strip() and "latest is run" not in ln]
    assert result.returncode == 2 and len(lines) == 1 and "no simulate.json there" in lines[0], result.stderr
    assert not (tmp_path / "r").exists()  # nothing written
