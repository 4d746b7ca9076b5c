"""The four-rule fuzzy rule base: LOW/HIGH shoulder labels on a log scale and product firing strengths.

Rules, in the paper's order: (LOW, LOW) -> q1, (LOW, HIGH) -> q2, (HIGH, LOW) -> q3, (HIGH, HIGH) -> q4.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

N_RULES = 4


@dataclass(frozen=True)
class Labels:
    """LOW/HIGH breakpoints of the two inputs of a rule base: mu_HIGH rises from a to b on a log1p scale."""

    a: tuple[float, float]
    b: tuple[float, float]

    def __post_init__(self) -> None:
        for a, b in zip(self.a, self.b):
            if not (0.0 <= a < b):
                raise ValueError(f"label breakpoints must satisfy 0 <= a < b, got a={a}, b={b}")


def high_membership(x: np.ndarray, a: float, b: float) -> np.ndarray:
    """Degree to which x is HIGH: clip((log1p x - log1p a) / (log1p b - log1p a), 0, 1)."""
    ga, gb = np.log1p(a), np.log1p(b)
    return np.clip((np.log1p(x) - ga) / (gb - ga), 0.0, 1.0)


def firing_strengths(x1: np.ndarray, x2: np.ndarray, labels: Labels) -> np.ndarray:
    """Normalised firing strengths phi of the four rules for inputs x1, x2 (...): (..., 4)."""
    h1 = high_membership(x1, labels.a[0], labels.b[0])
    h2 = high_membership(x2, labels.a[1], labels.b[1])
    l1, l2 = 1.0 - h1, 1.0 - h2
    w = np.stack([l1 * l2, l1 * h2, h1 * l2, h1 * h2], axis=-1)
    return w / w.sum(axis=-1, keepdims=True)


def rule_output(phi: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Q = sum_r phi_r q_r, summed in rule order so every batch shape gives the same bits: (...)."""
    return phi[..., 0] * q[..., 0] + phi[..., 1] * q[..., 1] + phi[..., 2] * q[..., 2] + phi[..., 3] * q[..., 3]
