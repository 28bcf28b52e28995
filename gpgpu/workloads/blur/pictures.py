"""The report's blur pictures: a deterministic test card, blurred by the float64 NumPy reference
that every blur cell was verified against, at the radii the run verified. The report reads results
only, so it does not re-run a device: these show what the verified computation does."""

from __future__ import annotations

import numpy as np

from gpgpu.workloads.blur import gaussian_weights, separable_reference
from gpgpu.workloads.spec import Picture

SIDE = 256
MAX_PANELS = 3  # radii shown beside the input


def test_card(side: int = SIDE, seed: int = 1234) -> np.ndarray:
    """float32 in [0, 1]: a gradient, a checkerboard, a disc, fine stripes and seeded noise, so
    both hard edges and fine texture show what each radius removes."""
    y, x = np.mgrid[0:side, 0:side] / side
    card = 0.25 + 0.5 * x
    checker = ((np.floor(x * 8) + np.floor(y * 8)) % 2 == 0) & (y < 0.5) & (x < 0.5)
    card = np.where(checker, 0.9, card)
    disc = (x - 0.72) ** 2 + (y - 0.3) ** 2 < 0.18**2
    card = np.where(disc, 0.1, card)
    stripes = (y > 0.6) & (x < 0.45)
    card = np.where(stripes, 0.5 + 0.45 * np.sign(np.sin(2 * np.pi * x * side / 6)), card)
    speckle = (y > 0.6) & (x > 0.55)
    noise = np.random.default_rng(seed).random((side, side))
    card = np.where(speckle, noise, card)
    return np.clip(card, 0.0, 1.0).astype(np.float32)


def pictures(verified: list[dict]) -> list[Picture]:
    """The test card and its reference blur at (up to three of) the verified radii."""
    radii = sorted({int(p["radius"]) for p in verified if "radius" in p})
    if not radii:
        return []
    card = test_card()
    if len(radii) > MAX_PANELS:
        picks = np.linspace(0, len(radii) - 1, MAX_PANELS).round().astype(int)
        radii = [radii[i] for i in sorted(set(picks))]
    panels = [("input", card)] + [(f"radius {r} (sigma {r / 3:.2g})", separable_reference(card, gaussian_weights(r)))
                                  for r in radii]
    caption = (f"A {card.shape[0]}x{card.shape[1]} test card and its blur at radius {', '.join(map(str, radii))}, "
               "rendered by the float64 NumPy reference the blur cells were verified against (not a device's "
               "output: the report reads results only).")
    return [Picture("Blur pictures", panels, caption)]
