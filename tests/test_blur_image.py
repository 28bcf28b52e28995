"""Real images through OpenImageIO: the astronaut (scikit-image's test image) blurred by every
kernel backend equals the NumPy float64 result; `gpgpu blur` writes a PNG that opens."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import first_kernel_backend, kernel_device_slugs, open_all

from gpgpu.commands import blur_image
from gpgpu.errors import GpgpuError
from gpgpu.workloads import imageio
from gpgpu.workloads.blur import separable_reference

skimage_data = pytest.importorskip("skimage.data", reason="scikit-image comes with the test extra")
pytest.importorskip("OpenImageIO", reason="OpenImageIO comes with the image extra")
ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def astronaut_png(tmp_path_factory) -> Path:
    pixels = skimage_data.astronaut()  # 512 x 512 x 3 uint8
    path = tmp_path_factory.mktemp("img") / "astronaut.png"
    imageio.write(path, imageio.Picture(pixels.astype(np.float32) / 255, ["R", "G", "B"], "uint8", -1))
    return path


def test_oiio_round_trip_keeps_channels_depth_and_values(astronaut_png, tmp_path):
    picture = imageio.read(astronaut_png)
    assert picture.pixels.shape == (512, 512, 3) and picture.format == "uint8"
    assert np.array_equal(np.round(picture.pixels * 255).astype(np.uint8), skimage_data.astronaut())
    rgba = imageio.Picture(np.dstack([picture.pixels, np.ones((512, 512, 1), np.float32)]),
                           ["R", "G", "B", "A"], "float", 3)
    imageio.write(tmp_path / "rgba.exr", rgba)
    back = imageio.read(tmp_path / "rgba.exr")
    assert back.channel_names == ["R", "G", "B", "A"] and back.alpha_channel == 3
    assert np.array_equal(back.pixels, rgba.pixels)


def kernel_variants():
    from gpgpu import workloads

    spec = workloads.get("blur")
    return [(slug, v) for slug in kernel_device_slugs() for v in spec.backend_variants(slug.split(":")[0])
            if not spec.variant(v).baseline]


@pytest.mark.parametrize("slug, variant", kernel_variants())
def test_astronaut_blurred_on_each_backend_equals_numpy(astronaut_png, slug, variant):
    pixels = imageio.read(astronaut_png).pixels[:160, :96]  # non-square on purpose
    blurred, checks = blur_image.blur_picture(pixels, 1.5, open_all()[slug], variant)
    _, weights = blur_image.weights_for(1.5)
    for c in range(3):
        want = separable_reference(pixels[:, :, c], weights)
        assert np.max(np.abs(blurred[:, :, c] - want)) <= checks[c].tolerance
    assert all(c.max_abs_err <= c.tolerance for c in checks)


def test_gpgpu_blur_writes_a_png_that_opens(astronaut_png, tmp_path):
    out = tmp_path / "blurred.png"
    result = subprocess.run([sys.executable, "-m", "gpgpu", "blur", str(astronaut_png), str(out),
                             "--sigma", "2"], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr
    assert "verified against NumPy float64" in result.stdout
    written = imageio.read(out)
    assert written.pixels.shape == (512, 512, 3) and written.format == "uint8"
    _, weights = blur_image.weights_for(2.0)
    want = separable_reference(imageio.read(astronaut_png).pixels[:, :, 0], weights)
    # uint8 storage rounds: within one LSB of the float64 result
    assert np.max(np.abs(written.pixels[:, :, 0] - want)) <= 1 / 255 + 1e-6


def test_unreadable_and_missing_images_give_one_line_errors(tmp_path):
    bad = tmp_path / "bad.png"
    bad.write_text("not an image")
    for path in (bad, tmp_path / "missing.tif"):
        result = subprocess.run([sys.executable, "-m", "gpgpu", "blur", str(path), str(tmp_path / "o.png"),
                                 "--sigma", "1"], cwd=ROOT, capture_output=True, text=True, timeout=120)
        assert result.returncode == 2
        assert len(result.stderr.strip().splitlines()) == 1 and "gpgpu: error: image" in result.stderr


def test_sigma_limits():
    with pytest.raises(GpgpuError, match="sigma <= 10.67"):
        blur_image.weights_for(11)
    with pytest.raises(GpgpuError, match="positive"):
        blur_image.weights_for(0)
    radius, w = blur_image.weights_for(2.0)
    assert radius == 6 and abs(w.sum() - 1) < 1e-15


def test_gpgpu_run_takes_an_image_as_the_input_of_blur_cells(astronaut_png, tmp_path):
    db = tmp_path / "r.sqlite"
    result = subprocess.run([sys.executable, "-m", "gpgpu", "run", "--quick", "--no-ceilings", "--workload", "blur",
                             "--backend", first_kernel_backend(), "--backend", "numpy", "--variant", "separable-global",
                             "--variant", "library", "--set", "radius=1", "--set", f"input={astronaut_png}",
                             "--set", "data=normal,integer", "--db", str(db)],
                            cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr
    from gpgpu.harness.results import load, parse_run_ref

    cells = load(parse_run_ref(str(db)))["cells"]
    assert cells and all(c["params"]["input"] == str(astronaut_png) for c in cells)
    # the one planned skip: integer weights overflow uint8 storage (the quick preset's rgba8 cells)
    skipped = [c for c in cells if c["status"] == "skipped"]
    assert all(c["params"]["pixel"] == "rgba8" and c["params"]["data"] == "integer" for c in skipped)
    assert {c["status"] for c in cells if c not in skipped} == {"verified"}
    assert {c["params"]["pixel"] for c in cells if c["status"] == "verified"} == {"r32f", "rgba32f", "rgba8"}


def test_a_missing_input_file_is_a_one_line_error(tmp_path):
    result = subprocess.run([sys.executable, "-m", "gpgpu", "run", "--quick", "--workload", "blur",
                             "--set", "input=/nowhere/x.png", "--db", str(tmp_path / "r.sqlite")],
                            cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert result.returncode == 2
    assert "unknown value for axis input: '/nowhere/x.png'; valid: random, a path to an image file" in result.stderr
