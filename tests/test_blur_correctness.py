"""The blur reference and check themselves: clamp to edge, normalised weights, and a border bug
that the interior/border split catches. Every variant on every device is tests/test_correctness.py."""

from __future__ import annotations

import numpy as np

from gpgpu.workloads import get
from gpgpu.workloads.blur import gaussian_weights, separable_reference
from gpgpu.workloads.spec import Cell

BLUR = get("blur")


def test_reference_is_clamp_to_edge_and_normalised():
    w = gaussian_weights(3)
    assert abs(w.sum() - 1) < 1e-15 and len(w) == 7
    flat = np.full((16, 16), 0.25, np.float32)
    assert np.allclose(separable_reference(flat, w), 0.25)  # clamping keeps a constant image
    step = np.zeros((8, 8), np.float32)
    step[:, 0] = 1.0
    blurred = separable_reference(step, w)
    # the left edge pixel sees itself repeated r times beyond the border, not zeros
    assert blurred[4, 0] > 0.5 > blurred[4, 3] > 0


def test_a_border_bug_fails_the_check():
    cell = Cell("blur", "separable-global", "x:y", (("size", 64), ("radius", 4), ("data", "normal"),
                                                    ("input", "random"), ("host_memory", "copy"), ("group", "16x16"),
                                                    ("weights", "global")))
    inputs = BLUR.make_inputs(cell.p, np.random.default_rng(2))
    ref = BLUR.reference(cell.p, inputs)
    zero_padded = np.pad(inputs["image"].astype(np.float64), 4)  # zeros instead of clamping
    r = 4
    rows = sum(inputs["weights64"][k] * zero_padded[:, k:k + 64] for k in range(9))[r:-r]
    cols = sum(inputs["weights64"][k] * np.pad(rows, ((r, r), (0, 0)))[k:k + 64] for k in range(9))
    check = BLUR.check(cell, inputs, ref, {"image": cols.astype(np.float32)})
    assert not check.ok and "interior" in check.detail
