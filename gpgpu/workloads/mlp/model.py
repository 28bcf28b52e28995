"""The model the mlp workload runs: a 64 -> 128 -> 64 -> 10 multilayer perceptron (ReLU hidden
layers, softmax output) trained here, in NumPy float64, on scikit-learn's bundled digits data set
(1797 8x8 greyscale images of the digits 0-9, shipped with scikit-learn: nothing is downloaded).

Training: a seeded split (360 held-out images, the rest to train), pixels scaled to [0, 1], He
initialisation, minibatch Adam on the mean cross-entropy for a fixed number of epochs, all
seeded: the same weights in every process (about a second on a laptop core; trained once per
machine, then read from the user's cache: trained_params).
The weights are then rounded to float32, the model every backend runs; its float64 evaluation on
the held-out split is the accuracy the workload reports."""

from __future__ import annotations

import functools
import hashlib
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

SIZES = (64, 128, 64, 10)  # input pixels, two hidden layers, classes
SEED = 20240611
HELD_OUT = 360
EPOCHS = 60
MINIBATCH = 64
LEARNING_RATE = 3e-3
BETAS = (0.9, 0.999)


@dataclass(frozen=True)
class Model:
    weights: tuple[np.ndarray, ...]  # float32 (out, in) per layer, the PyTorch Linear convention
    biases: tuple[np.ndarray, ...]  # float32 (out,)
    test_x: np.ndarray  # float32 (360, 64), pixels / 16
    test_y: np.ndarray  # int64 labels
    accuracy: float  # of the float32 weights evaluated in float64 on the held-out split

    def parameters(self) -> dict[str, np.ndarray]:
        named = {}
        for i, (w, b) in enumerate(zip(self.weights, self.biases), start=1):
            named[f"w{i}"], named[f"b{i}"] = w, b
        return named


def load_digits_split() -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    try:
        from sklearn.datasets import load_digits
    except ImportError as exc:
        raise ImportError("the mlp workload trains on scikit-learn's digits: pip install 'gpgpu-bench[model]'") from exc
    digits = load_digits()
    x = digits.data.astype(np.float64) / 16.0
    y = digits.target.astype(np.int64)
    order = np.random.default_rng(SEED).permutation(len(y))
    test, train = order[:HELD_OUT], order[HELD_OUT:]
    return x[train], y[train], x[test], y[test]


def forward(params: list[np.ndarray], x: np.ndarray) -> list[np.ndarray]:
    """Activations of every layer (the last: logits), float64."""
    out = [x]
    layers = len(params) // 2
    for i in range(layers):
        pre = out[-1] @ params[2 * i].T + params[2 * i + 1]
        out.append(np.maximum(pre, 0.0) if i < layers - 1 else pre)
    return out


def softmax(z: np.ndarray) -> np.ndarray:
    e = np.exp(z - z.max(axis=1, keepdims=True))
    return e / e.sum(axis=1, keepdims=True)


def gradients(params: list[np.ndarray], x: np.ndarray, y: np.ndarray) -> list[np.ndarray]:
    """Backpropagation of the mean cross-entropy of softmax(logits)."""
    acts = forward(params, x)
    delta = softmax(acts[-1])
    delta[np.arange(len(y)), y] -= 1.0
    delta /= len(y)
    grads = [None] * len(params)
    for i in reversed(range(len(params) // 2)):
        grads[2 * i] = delta.T @ acts[i]
        grads[2 * i + 1] = delta.sum(axis=0)
        if i:
            delta = (delta @ params[2 * i]) * (acts[i] > 0)
    return grads


def train(x: np.ndarray, y: np.ndarray, rng: np.random.Generator) -> list[np.ndarray]:
    params = []
    for fan_in, fan_out in zip(SIZES[:-1], SIZES[1:]):
        params += [rng.standard_normal((fan_out, fan_in)) * np.sqrt(2.0 / fan_in), np.zeros(fan_out)]
    first, second = [np.zeros_like(p) for p in params], [np.zeros_like(p) for p in params]
    step = 0
    for _ in range(EPOCHS):
        order = rng.permutation(len(y))
        for start in range(0, len(y), MINIBATCH):
            batch = order[start:start + MINIBATCH]
            step += 1
            for p, g, m, v in zip(params, gradients(params, x[batch], y[batch]), first, second):
                m *= BETAS[0]
                m += (1 - BETAS[0]) * g
                v *= BETAS[1]
                v += (1 - BETAS[1]) * g * g
                p -= LEARNING_RATE * (m / (1 - BETAS[0] ** step)) / (np.sqrt(v / (1 - BETAS[1] ** step)) + 1e-8)
    return params


def trained_params(train_x: np.ndarray, train_y: np.ndarray) -> list[np.ndarray]:
    """The float32 parameters, trained once per machine: every device's worker process of a run
    would otherwise train the same seeded model again (about a second each). The cache file is
    keyed by this module's source, the seed and the data, so any change trains anew."""
    from gpgpu.backends.base import cache_dir

    basis = Path(__file__).read_bytes() + str(SEED).encode() + train_x.tobytes() + train_y.tobytes()
    path = cache_dir("mlp") / f"{hashlib.sha256(basis).hexdigest()[:20]}.npz"
    if path.exists():
        with np.load(path) as stored:
            return [stored[f"p{i}"] for i in range(len(stored.files))]
    params = [p.astype(np.float32) for p in train(train_x, train_y, np.random.default_rng(SEED))]
    partial = path.with_suffix(f".{os.getpid()}.tmp.npz")
    np.savez(partial, **{f"p{i}": p for i, p in enumerate(params)})
    os.replace(partial, path)  # atomic: a concurrent worker reads a whole file or none
    return params


@functools.cache
def trained() -> Model:
    """The trained model, once per process (its parameters once per machine: trained_params)."""
    train_x, train_y, test_x, test_y = load_digits_split()
    params = trained_params(train_x, train_y)
    test32 = test_x.astype(np.float32)
    logits = forward([p.astype(np.float64) for p in params], test32.astype(np.float64))[-1]
    accuracy = float((logits.argmax(axis=1) == test_y).mean())
    return Model(tuple(params[0::2]), tuple(params[1::2]), test32, test_y, accuracy)
