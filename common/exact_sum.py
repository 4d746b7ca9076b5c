"""Averages that do not depend on summation order: every runner reports the same bits for the same rewards."""

from __future__ import annotations

import math
from collections.abc import Iterable


class ExactSum:
    """A running sum kept exactly (Shewchuk's non-overlapping partials, the algorithm of `math.fsum`): its
    `total` is the correctly rounded sum of every value added, in any order and in any number of calls."""

    def __init__(self, partials: Iterable[float] = ()):
        self.partials = [float(p) for p in partials]

    def add(self, values: Iterable[float]) -> None:
        partials = self.partials
        for x in map(float, values):
            i = 0
            for y in partials:
                if abs(x) < abs(y):
                    x, y = y, x
                hi = x + y
                lo = y - (hi - x)
                if lo:
                    partials[i] = lo
                    i += 1
                x = hi
            partials[i:] = [x]

    @property
    def total(self) -> float:
        return math.fsum(self.partials)


def exact_mean(values: Iterable[float], count: int) -> float:
    """The correctly rounded sum of `values` over `count` (nan when there are none)."""
    return math.fsum(values) / count if count else float("nan")
