"""The beacon link in-process: which of a team's beacons reach each UAV and what the heard ones announce. The
in-process runner, the env's fuzzy team, `prl.env` and its vector form all draw and count them here, so they agree
bit for bit."""

from __future__ import annotations

import numpy as np

from common.config import Scenario
from common.geometry import distances
from common.rng import make_rng


def beacon_links(scenario: Scenario, seeds: list[int], placement: str) -> list[np.random.Generator] | None:
    """The generators of B runs' beacon losses, one per run (role `link`, `test-link` on test placements): what the
    in-process runner, the env's fuzzy team and both envs draw from; None when every beacon arrives."""
    if scenario.link.beacon_heard_probability() >= 1:
        return None
    role = "test-link" if placement == "test" else "link"
    return [make_rng(seed, role) for seed in seeds]


def beacons_arrived(scenario: Scenario, links: list[np.random.Generator], n: int) -> np.ndarray:
    """(B, N, N) which beacon of each peer (column) reached each UAV (row) this cycle: one draw per pair from each
    run's generator of `beacon_links`."""
    return np.stack([rng.random((n, n)) for rng in links]) < scenario.link.beacon_heard_probability()


def announcement_counts(scenario: Scenario, own_pos: np.ndarray, beacon_pos: np.ndarray, arrived: np.ndarray | None,
                        tracked: np.ndarray) -> np.ndarray:
    """(B, N, T) how many peers' last beacons heard by each UAV (at own_pos (B, N, 2)) announce each target: the
    beacons sent from beacon_pos (B, N, 2) within `link.comm_range` that arrived, each with its tracked set (B, N, T)."""
    n = own_pos.shape[1]
    heard = distances(own_pos, beacon_pos[:, None]) <= scenario.link.comm_range                  # (B, N, N)
    heard[:, np.arange(n), np.arange(n)] = False
    if arrived is not None:
        heard &= arrived
    return np.matmul(heard.astype(np.int64), tracked.astype(np.int64))
