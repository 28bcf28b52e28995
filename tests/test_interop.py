"""The interop hand-offs (gpgpu/workloads/interop, the top-level interop package): every path
present here delivers the data bit for bit, the DLPack paths share memory (same pointer, a write
seen on the other side) while their staged twins copy, paths not offered here skip with the right
reason, images survive a round trip to a file, and the particle pipeline's PNG shows the particles
where they project."""

from __future__ import annotations

import argparse

import numpy as np
import pytest
from conftest import open_all

from gpgpu import workloads
from gpgpu.harness.measure import MeasureConfig, measure
from gpgpu.workloads.interop import SPECIALS, bit_equal, handoff_data
from gpgpu.workloads.spec import Cell

SPEC = workloads.get("interop")
QUICK = MeasureConfig(warmup=0, min_samples=2, max_samples=2, budget_s=0.0, end_to_end_budget_s=0.0)
ODD = 4099  # not a power of two, not a whole number of anything


def devices_of(backend: str) -> list[str]:
    return [slug for slug in open_all() if slug.startswith(backend + ":")]


def measured(variant: str, slug: str, seed: int = 7, **params) -> dict:
    state = SPEC.params_for(variant, params)
    cell = Cell("interop", variant, slug, tuple(state.items()))
    inputs = SPEC.make_inputs(cell.p, np.random.default_rng(seed))
    return measure(cell, SPEC, open_all()[slug], inputs, SPEC.reference(cell.p, inputs), QUICK)


def owned_cells(kind: str):
    """(variant, device) for every variant of a kind (trait) on every device of a backend that declares it."""
    for variant in SPEC.variants.values():
        if not variant.has(kind):
            continue
        for slug in open_all():
            if variant.name in SPEC.backend_variants(slug.split(":")[0]):
                yield variant.name, slug


BUFFER_CELLS = [(v, s, d) for kind in ("gl", "jax", "numpy", "cupy") for v, s in owned_cells(kind)
                for d in ("forward", "back", "both")]


@pytest.mark.parametrize("variant, slug, direction", BUFFER_CELLS)
def test_every_buffer_path_present_delivers_the_data_bit_for_bit(variant, slug, direction):
    got = measured(variant, slug, n=ODD, direction=direction)
    assert got["status"] in ("verified", "skipped"), got["reason"]
    if got["status"] == "skipped":
        assert got["reason"].strip()
    else:
        assert got["check"]["ok"] and got["check_after"]["ok"], got["check"]["detail"]


def test_the_staged_and_dlpack_paths_run_on_the_cpu_devices():
    if "warp:cpu" not in open_all():
        pytest.skip("warp:cpu is not available here")
    for variant in ("gl-warp-staged", "warp-jax-dlpack", "warp-jax-staged", "warp-numpy-dlpack", "warp-numpy-staged"):
        got = measured(variant, "warp:cpu", n=ODD, direction="forward")
        assert got["status"] == "verified", f"{variant}: {got['reason']}"
    for slug in devices_of("opencl"):
        assert measured("gl-cl-staged", slug, n=ODD, direction="both")["status"] == "verified"


def test_dlpack_shares_memory_and_the_staged_twin_copies():
    wp = pytest.importorskip("warp")
    pytest.importorskip("jax")
    from interop import dlpack, staged

    x = handoff_data(ODD, np.random.default_rng(1))
    source = wp.array(x, device="cpu")
    for peer in ("jax", "numpy"):
        view = dlpack.TO_PEER[peer](source)
        assert dlpack.shares_memory(source, view) == (True, True), peer
        assert bit_equal(np.asarray(view), x)[0]
    import jax

    copied = staged.jax_from_host(source.numpy(), jax.devices("cpu")[0])  # device_put alone would alias it
    assert dlpack.shares_memory(source, copied) == (False, False)
    back = dlpack.jax_to_warp(staged.jax_from_host(x, jax.devices("cpu")[0]))
    assert bit_equal(back.numpy(), x)[0]


def test_the_check_catches_a_changed_bit_and_a_staged_copy_that_is_no_copy():
    x = handoff_data(64, np.random.default_rng(2))
    assert np.isnan(x[-1]) and np.signbit(x[-4]) and x[-3] == SPECIALS[1]  # the specials are in
    cell = Cell("interop", "warp-jax-staged", "warp:cpu", (("n", 64), ("direction", "forward")))
    wrong = x.copy()
    wrong.view(np.uint32)[-1] ^= 1  # another NaN payload: equal as floats never, as bits not either
    assert not SPEC.check(cell, {"x": x}, {}, {"forward": wrong}).ok
    no_copy = {"forward": x, "same_pointer": np.array([True]), "mutation_seen": np.array([True])}
    assert "nothing was copied" in SPEC.check(cell, {"x": x}, {}, no_copy).detail
    dlpack_cell = Cell("interop", "warp-jax-dlpack", "warp:cpu", cell.params)
    copied = {"forward": x, "same_pointer": np.array([False]), "mutation_seen": np.array([False])}
    assert not SPEC.check(dlpack_cell, {"x": x}, {}, copied).ok


def test_paths_not_offered_here_skip_with_the_right_reason():
    for slug in devices_of("opencl"):
        device = open_all()[slug]
        if "cl_khr_gl_sharing" not in device.info.extensions:
            got = measured("gl-cl-sharing", slug, n=ODD)
            assert got["status"] == "skipped" and "does not offer cl_khr_gl_sharing" in got["reason"]
    if "warp:cpu" in open_all():
        got = measured("gl-warp-registered", "warp:cpu", n=ODD)
        assert got["status"] == "skipped" and "CUDA" in got["reason"] and "RegisteredGLBuffer" in got["reason"]
        got = measured("warp-cupy-dlpack", "warp:cpu", n=ODD)
        assert got["status"] == "skipped" and "CUDA memory" in got["reason"]
        got = measured("warp-numpy-dlpack", "warp:cpu", n=ODD, direction="both")
        assert got["status"] == "skipped" and "read-only" in got["reason"]
        got = measured("particles-gl-vbo", "warp:cpu", n=256, strategy="sharing")
        assert got["status"] == "skipped" and "OpenCL's" in got["reason"]


def test_without_openimageio_the_file_paths_skip_with_that_reason(monkeypatch):
    """A machine without OpenImageIO (the GPU box's bundle) skips the cells that end in a file."""
    from interop import files

    monkeypatch.setattr(files, "missing", lambda: files.MISSING)
    image_cells = list(owned_cells("image"))[:1]
    pipeline_cells = [("particles-gl-vbo", s) for s in (devices_of("opencl") + devices_of("warp"))[:1]]
    assert image_cells and pipeline_cells
    for variant, slug in image_cells:
        got = measured(variant, slug, n=1000, pixel="rgba8")
        assert got["status"] == "skipped" and "OpenImageIO is not installed" in got["reason"]
    for variant, slug in pipeline_cells:
        got = measured(variant, slug, n=256, strategy="staged", stage="frame", frame=64)
        assert got["status"] == "skipped" and "OpenImageIO is not installed" in got["reason"]


@pytest.mark.parametrize("variant, slug", list(owned_cells("image")))
@pytest.mark.parametrize("pixel", ["rgba8", "rgba32f"])
def test_an_image_survives_the_device_and_a_file(variant, slug, pixel):
    got = measured(variant, slug, n=1000, pixel=pixel)  # 32 x 32: rows made whole
    assert got["status"] == "verified", got["reason"]
    assert "in the file" in got["check"]["detail"]


def test_alpha_survives_the_file_only_unassociated(tmp_path):
    """OpenImageIO premultiplies a PNG's alpha unless told not to: interop.files tells it."""
    pytest.importorskip("OpenImageIO")
    from interop import files

    pixels = np.random.default_rng(3).integers(0, 256, (17, 9, 4), dtype=np.uint8)
    files.write_pixels(tmp_path / "a.png", pixels)
    assert bit_equal(files.read_pixels(tmp_path / "a.png", np.uint8), pixels)[0]


@pytest.mark.parametrize("slug", devices_of("opencl") + devices_of("warp"))
@pytest.mark.parametrize("stage", ["step", "frame"])
def test_the_particle_pipeline_draws_what_it_simulated(slug, stage):
    got = measured("particles-gl-vbo", slug, n=3000, strategy="staged", stage=stage, frame=128)
    assert got["status"] == "verified", got["reason"]
    assert "0 stray, 0 missing" in got["check"]["detail"]


def test_a_frame_drawn_elsewhere_does_not_match():
    from interop.frames import expected_pixels, frame_matches

    positions = np.c_[np.random.default_rng(4).uniform(-1, 1, (500, 3)), np.ones(500)].astype(np.float32)
    frame = expected_pixels(positions, 64, 64)[:, :, None].astype(np.uint8) * 255
    assert frame_matches(frame, positions)[0]
    moved = positions.copy()
    moved[:, 0] += 0.25  # eight pixels to the right
    assert not frame_matches(frame, moved)[0]


def test_the_command_measures_and_pairs_each_path_with_its_twin(tmp_path):
    if "warp:cpu" not in open_all():
        pytest.skip("warp:cpu is not available here")
    from gpgpu.commands import interop

    matrix = tmp_path / "m.toml"
    matrix.write_text('[measure]\nbudget_s = 0.01\nmin_samples = 2\n\n[[interop]]\n'
                      'variants = ["warp-numpy-dlpack", "warp-numpy-staged", "gl-warp-registered"]\n'
                      'backends = ["warp"]\nn = ["2^12"]\ndirection = ["forward"]\n')
    args = argparse.Namespace(matrix=str(matrix), variant=[], backend=[], device=["warp:cpu"], set=[],
                              budget=None, timeout=None, seed=None, db=str(tmp_path / "r.sqlite"))
    import io

    out = io.StringIO()
    assert interop.main(args, ["interop"], out) == 0
    text = out.getvalue()
    assert "warp-numpy-dlpack" in text and "path / twin" in text
    assert "gl-warp-registered on warp:cpu: wp.RegisteredGLBuffer" in text
    assert interop.twin_of("gl-warp-registered") == "gl-warp-staged" and interop.twin_of("gl-cl-staged") is None
