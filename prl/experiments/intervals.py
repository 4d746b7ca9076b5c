"""Confidence intervals for the results tables: seeded percentile bootstrap, numpy only."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

BOOTSTRAP_RESAMPLES = 10_000


@dataclass(frozen=True)
class Estimate:
    mean: float
    low: float
    high: float

    def overlaps(self, other: Estimate) -> bool:
        return self.low <= other.high and other.low <= self.high


def mean_ci(samples: np.ndarray, seed: int = 0, level: float = 0.95) -> Estimate:
    """Mean of `samples` with its percentile-bootstrap confidence interval."""
    x = np.asarray(samples, dtype=float)
    idx = np.random.default_rng(seed).integers(0, len(x), size=(BOOTSTRAP_RESAMPLES, len(x)))
    means = x[idx].mean(axis=1)
    tail = (1 - level) / 2 * 100
    return Estimate(float(x.mean()), float(np.percentile(means, tail)), float(np.percentile(means, 100 - tail)))


def ratio_ci(after: np.ndarray, before: np.ndarray, seed: int = 0, level: float = 0.95) -> Estimate:
    """mean(after) / mean(before) with a bootstrap interval that resamples both columns independently."""
    a, b = np.asarray(after, dtype=float), np.asarray(before, dtype=float)
    rng = np.random.default_rng(seed)
    ra = a[rng.integers(0, len(a), size=(BOOTSTRAP_RESAMPLES, len(a)))].mean(axis=1)
    rb = b[rng.integers(0, len(b), size=(BOOTSTRAP_RESAMPLES, len(b)))].mean(axis=1)
    ratios = ra / rb
    tail = (1 - level) / 2 * 100
    return Estimate(float(a.mean() / b.mean()), float(np.percentile(ratios, tail)),
                    float(np.percentile(ratios, 100 - tail)))
