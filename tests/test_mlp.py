"""mlp: the model trains to >= 95 % held-out accuracy on scikit-learn's digits, deterministically;
every variant on every device agrees with the float64 model (argmax on every row, probabilities
within the carried bound) at batch sizes that are no whole tile; the check rejects wrong models."""

from __future__ import annotations

import secrets

import numpy as np
import pytest
from conftest import open_all

from gpgpu.harness.measure import MeasureConfig, measure
from gpgpu.workloads import get
from gpgpu.workloads.mlp import layer_params, propagate, softmax64
from gpgpu.workloads.mlp.model import SEED as MODEL_SEED
from gpgpu.workloads.mlp.model import load_digits_split, train, trained
from gpgpu.workloads.spec import Cell

MLP = get("mlp")
SEED = secrets.randbits(32)
QUICK = MeasureConfig(warmup=0, min_samples=2, max_samples=2, budget_s=0.01, end_to_end_budget_s=0.0)
BATCHES = (1, 37, 300)  # one image, a partial tile, more rows than the held-out split has (repeated)
SMALL = {"tile": "16x32x16", "block": "2x4", "vector": 4, "group": "32x4"}


def cell(slug: str, variant: str, **params) -> Cell:
    given = {**SMALL, **params}
    values = {a: given.get(a, MLP.axes[a].default[0]) for a in MLP.variant_axes(variant)}
    return Cell("mlp", variant, slug, tuple(values.items()))


def draw(c: Cell) -> tuple[dict, dict]:
    inputs = MLP.make_inputs(c.p, np.random.default_rng(SEED))
    return inputs, MLP.reference(c.p, inputs)


def cases():
    for slug in open_all():
        backend = slug.split(":")[0]
        impl = MLP.implementations(backend)
        for variant in MLP.backend_variants(backend):
            if impl and variant in getattr(impl, "IMPLEMENTATIONS", {}):
                yield pytest.param(slug, variant, id=f"{slug}-{variant}")


def test_the_model_reaches_95_percent_on_held_out_digits():
    model = trained()
    assert model.accuracy >= 0.95, f"held-out accuracy {model.accuracy:.3f}"
    assert model.test_x.shape == (360, 64) and model.test_x.dtype == np.float32
    assert [w.shape for w in model.weights] == [(128, 64), (64, 128), (10, 64)]
    assert trained() is model  # trained once per process


def test_training_is_seeded():
    train_x, train_y, _, _ = load_digits_split()
    again = train(train_x[:200], train_y[:200], np.random.default_rng(MODEL_SEED))
    twice = train(train_x[:200], train_y[:200], np.random.default_rng(MODEL_SEED))
    assert all(np.array_equal(a, b) for a, b in zip(again, twice))


@pytest.mark.parametrize("slug, variant", cases())
def test_every_variant_matches_the_float64_model(slug, variant):
    for batch in BATCHES:
        c = cell(slug, variant, batch=batch)
        inputs, ref = draw(c)
        got = measure(c, MLP, open_all()[slug], inputs, ref, QUICK)
        assert got["status"] == "verified", f"seed {SEED} {c.key()}: {got['status']}: {got['reason']}"
        assert got["check"]["ok"] and got["check_after"]["ok"]
        assert "argmax identical on every row" in got["check"]["detail"]


def test_the_bound_holds_a_float32_forward_pass_and_is_tight_enough():
    """NumPy's float32 layers land inside the carried bound, and the bound on the logits is far
    below the narrowest margin between a row's top two classes: no rounding can flip a prediction."""
    c = cell("numpy:cpu", "library", batch=360)
    inputs, ref = draw(c)
    h = inputs["x"]
    layers = layer_params(inputs)
    for index, (w, b) in enumerate(layers):
        h = h @ w.T + b
        h = np.maximum(h, np.float32(0)) if index < len(layers) - 1 else h
    logits64, err = propagate(inputs["x"], layers)
    assert (np.abs(h.astype(np.float64) - logits64) <= err).all()
    assert 2 * err.max() < ref["margin"].min()
    assert MLP.check(c, inputs, ref, {"p": softmax64(h.astype(np.float64)).astype(np.float32)}).ok


def test_check_rejects_wrong_models():
    c = cell("numpy:cpu", "library", batch=64)
    inputs, ref = draw(c)
    right = ref["p"].astype(np.float32)
    assert MLP.check(c, inputs, ref, {"p": right}).ok
    layers = layer_params(inputs)
    x64 = inputs["x"].astype(np.float64)

    def model(relu: bool = True, bias: bool = True) -> np.ndarray:
        h = x64
        for index, (w, b) in enumerate(layers):
            h = h @ w.T.astype(np.float64) + (b if bias else 0)
            h = np.maximum(h, 0) if relu and index < len(layers) - 1 else h
        return softmax64(h).astype(np.float32)

    swapped = right.copy()
    top = right[0].argmax()
    swapped[0, [top, (top + 1) % 10]] = swapped[0, [(top + 1) % 10, top]]  # a prediction flipped
    perturbed = right.copy()
    # past its own bound whatever right[5, 3] errs (a fixed 1e-4 was inside it for some draws)
    perturbed[5, 3] += 3 * ref["tol"][5, 3]
    unwritten = right.copy()
    unwritten[63] = np.nan
    logits = np.log(right)  # unnormalised: the softmax left out
    for name, out in (("no relu", model(relu=False)), ("no bias", model(bias=False)), ("argmax swapped", swapped),
                      ("one probability off", perturbed), ("unwritten row", unwritten), ("no softmax", logits),
                      ("float64", ref["p"])):
        verdict = MLP.check(c, inputs, ref, {"p": out})
        assert not verdict.ok, f"{name} passed: {verdict.detail}"


def test_work_is_images_and_traffic_counts_the_weights():
    c = cell("opencl:any", "naive", batch=4096)
    assert MLP.work(c).count == 4096 and MLP.work(c).unit == "images"
    t = MLP.traffic(c)
    weights = 64 * 128 + 128 + 128 * 64 + 64 + 64 * 10 + 10
    assert t.bytes == 4 * (4096 * 64 + weights + 4096 * 10)
    assert t.flops == 2 * 4096 * (64 * 128 + 128 * 64 + 64 * 10) and t.kind == "fma"
    assert MLP.readout.headline == "work"
