"""One statistics type with a fixed field list (pytest-benchmark style)."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np


@dataclass(frozen=True)
class Stats:
    """Summary of one sample set, in seconds. `rel_noise` is IQR / median (the spread of samples);
    `median_rel_error` estimates the relative standard error of the median, the stopping rule."""

    n: int
    median: float
    mean: float
    min: float
    max: float
    stdev: float
    q25: float
    q75: float
    iqr: float
    rel_noise: float
    median_rel_error: float

    @classmethod
    def from_samples(cls, samples: list[float] | np.ndarray) -> "Stats":
        x = np.asarray(samples, dtype=np.float64)
        if x.size == 0:
            raise ValueError("no samples")
        q25, median, q75 = (float(v) for v in np.percentile(x, [25, 50, 75]))
        iqr = q75 - q25
        rel_noise = iqr / median if median > 0 else math.inf
        # A robust sigma (IQR / 1.349) and the asymptotic standard error of the median
        # (1.2533 sigma / sqrt(n)): robust to the odd preempted sample on a shared machine.
        median_rel_error = 1.2533 * (iqr / 1.349) / math.sqrt(x.size) / median if median > 0 else math.inf
        return cls(
            n=int(x.size),
            median=median,
            mean=float(x.mean()),
            min=float(x.min()),
            max=float(x.max()),
            stdev=float(x.std(ddof=1)) if x.size > 1 else 0.0,
            q25=q25,
            q75=q75,
            iqr=iqr,
            rel_noise=rel_noise,
            median_rel_error=median_rel_error,
        )

    def as_dict(self) -> dict[str, float]:
        return asdict(self)
