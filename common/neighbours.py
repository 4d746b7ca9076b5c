"""Neighbour queries: what lies within a range of each point, and each point's nearest source.

Small problems are solved by brute force in numpy; large ones (a big team with a finite sensing
range) with scipy's k-d tree, which returns the same sets in a fraction of the time. scipy.spatial is imported
only for those (`_tree`): it costs every process that imports the world 0.24 s here, and a small team never needs it.
"""

from __future__ import annotations

import itertools
import math
from typing import Any

import numpy as np

from common.geometry import squared_distances
from common.observation import EMPTY

BRUTE_FORCE_PAIRS = 1 << 15
"""Up to this many point-source pairs, brute force is faster than building a tree."""


def within(centres: np.ndarray, points: np.ndarray, radius: float) -> np.ndarray:
    """Indices of the points (B, P, 2) within `radius` (edges included) of each centre (B, Q, 2) of the same
    run, ascending, padded with EMPTY to the widest row (at least one column): (B * Q, W), rows in (run,
    centre) order. An infinite radius lists every point."""
    b, q, p = centres.shape[0], centres.shape[1], points.shape[1]
    if math.isinf(radius):
        return np.broadcast_to(np.arange(p), (b * q, p)).copy() if p else np.full((b * q, 1), EMPTY)
    if q * p <= BRUTE_FORCE_PAIRS:
        inside = squared_distances(centres, points) <= radius * radius           # (B, Q, P)
        row, index = np.nonzero(inside.reshape(b * q, p))
        return _pack(row, index, b * q)
    lists = [row for c, pts in zip(centres, points) for row in _tree(pts).query_ball_point(c, radius, return_sorted=True)]
    lengths = np.fromiter(map(len, lists), dtype=np.int64, count=b * q)
    flat = np.fromiter(itertools.chain.from_iterable(lists), dtype=np.int64, count=int(lengths.sum()))
    return _pack(np.repeat(np.arange(b * q), lengths), flat, b * q)


def within_lists(centres: np.ndarray, points: np.ndarray, radius: float) -> list[list[int]]:
    """`within` for one run, as lists: per centre (Q, 2), the indices of the points (P, 2) within `radius`,
    ascending, unpadded (the same sets, decided the same way)."""
    q, p = len(centres), len(points)
    if math.isinf(radius):
        every = list(range(p))
        return [every] * q
    if q * p <= BRUTE_FORCE_PAIRS:
        inside = squared_distances(centres[None], points[None])[0] <= radius * radius    # (Q, P)
        row, index = np.nonzero(inside)
        ends = np.cumsum(np.bincount(row, minlength=q)).tolist()
        flat = index.tolist()
        return [flat[a:b] for a, b in zip([0, *ends[:-1]], ends)]
    return _tree(points).query_ball_point(centres, radius, return_sorted=True).tolist()


def nearest(points: np.ndarray, sources: np.ndarray) -> np.ndarray:
    """Index of the nearest source (B, S, 2) to each point (B, P, 2) of each of B runs: (B, P)."""
    if points.shape[-2] * sources.shape[-2] <= BRUTE_FORCE_PAIRS:
        return squared_distances(points, sources).argmin(axis=-1)
    return np.stack([_tree(src).query(pts, k=1)[1] for pts, src in zip(points, sources)])


def _tree(points: np.ndarray) -> Any:
    from scipy.spatial import cKDTree  # only for large problems (module docstring)
    return cKDTree(points)


def _pack(row: np.ndarray, index: np.ndarray, rows: int) -> np.ndarray:
    """Row-major (row, index) pairs, sorted by row then index, into EMPTY-padded rows."""
    counts = np.bincount(row, minlength=rows)
    out = np.full((rows, max(1, int(counts.max(initial=0)))), EMPTY, dtype=np.int64)
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    out[row, np.arange(len(row)) - starts[row]] = index
    return out
