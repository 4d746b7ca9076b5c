"""Potentials, camera field-of-view sets and the common reward, vectorised over leading batch axes.

Every function works on arrays with any number of leading batch axes (runs, UAVs), so the
in-process runner computes a whole team, or many runs, in one pass, and an agent node computes
its single UAV with the same code. Sums over sources run in order (`ordered_sum`), so padding slots
that contribute exactly zero, wherever they sit, leave a result unchanged to the last bit: a batched
result, padded to the widest UAV, is the result of the same UAV computed alone.
"""

from __future__ import annotations

import numpy as np

FOV_COS_TOLERANCE = 1e-12
"""Relative slack on the cone test, so a target at exactly the cone edge counts as inside."""


def ordered_sum(x: np.ndarray) -> np.ndarray:
    """Sum over the last axis strictly left to right (numpy's own sum regroups by length)."""
    return np.cumsum(x, axis=-1)[..., -1]


def squared_distances(points: np.ndarray, sources: np.ndarray) -> np.ndarray:
    """Squared distance from each point (..., P, 2) to each source (..., S, 2): (..., P, S)."""
    dx = points[..., :, None, 0] - sources[..., None, :, 0]
    dy = points[..., :, None, 1] - sources[..., None, :, 1]
    return dx * dx + dy * dy


def distances(origin: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Distance from origin (..., 2) to each point (..., T, 2): (..., T)."""
    return np.hypot(points[..., 0] - origin[..., None, 0], points[..., 1] - origin[..., None, 1])


def potential(points: np.ndarray, sources: np.ndarray, charges: np.ndarray, d_floor: float) -> np.ndarray:
    """Sum over sources of charge / max(d, d_floor)^2 at each point: (..., P).

    `charges` (..., S) may be zero for sources to leave out (the UAV itself, unseen peers).
    """
    d2 = np.maximum(squared_distances(points, sources), d_floor * d_floor)
    return ordered_sum(charges[..., None, :] / d2)


def fov_sets(origin: np.ndarray, aims: np.ndarray, points: np.ndarray,
             half_angle_rad: float, max_range: float) -> np.ndarray:
    """Which points (..., T, 2) a camera at `origin` (..., 2) sees when aimed at each of `aims` (..., J, 2).

    Returns (..., J, T) booleans. A point is seen when the angle between it and the aim, as seen
    from the origin, is at most `half_angle_rad` (edges included) and it is within `max_range`.
    A point at the origin itself is seen whatever the aim; aiming at a point at the origin sees
    only the points at the origin.
    """
    aim_dx = aims[..., 0] - origin[..., None, 0]
    aim_dy = aims[..., 1] - origin[..., None, 1]
    pt_dx = points[..., 0] - origin[..., None, 0]
    pt_dy = points[..., 1] - origin[..., None, 1]
    aim_norm = np.hypot(aim_dx, aim_dy)
    pt_norm = np.hypot(pt_dx, pt_dy)
    dot = aim_dx[..., :, None] * pt_dx[..., None, :] + aim_dy[..., :, None] * pt_dy[..., None, :]
    bound = (np.cos(half_angle_rad) - FOV_COS_TOLERANCE) * aim_norm[..., :, None] * pt_norm[..., None, :]
    at_origin = (pt_norm == 0.0)[..., None, :]
    inside = (dot >= bound) & (aim_norm > 0.0)[..., :, None]
    return (inside | at_origin) & (pt_norm <= max_range)[..., None, :]


def reward(tracked: np.ndarray, distances: np.ndarray, values: np.ndarray, multiplicity: np.ndarray,
           d_floor: float, exponent: float) -> np.ndarray:
    """The common reward: sum over tracked targets n of V_n / (M_n * max(d_n, d_floor)^p): (...).

    `tracked`, `distances`, `values` and `multiplicity` (M_n, UAVs whose view holds n) are (..., T).
    """
    share = values / (np.maximum(multiplicity, 1) * np.maximum(distances, d_floor) ** exponent)
    return ordered_sum(np.where(tracked, share, 0.0))


N_MOVES = 8
"""The candidate locations of the motion policy: points on a circle of `move_step` around the UAV."""


def candidate_points(origin: np.ndarray, radius: float, arena_side: float, count: int = N_MOVES) -> np.ndarray:
    """`count` points uniformly spaced on a circle of `radius` around origin (..., 2), clamped into the arena."""
    angles = 2.0 * np.pi * np.arange(count) / count
    ring = radius * np.stack([np.cos(angles), np.sin(angles)], axis=-1)
    return np.clip(origin[..., None, :] + ring, 0.0, arena_side)
