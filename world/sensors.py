"""Simulated sensors (GPS, laser range finder, colour camera) and the world's ground truth.

`observe` gives every UAV of every run its observation, stacked along the leading axis in the
order (run, UAV): the targets and peers within the sensing range, in slots. `ground_truth` computes
what each UAV's camera really holds and its reward, for the world-state message and for checking
the agents' own reward computation.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from common.config import Scenario
from common.geometry import distances, fov_sets, reward
from common.neighbours import within, within_lists
from common.observation import EMPTY, Observation, by_index
from world.dynamics import World


def observe(world: World, phase: str) -> Observation:
    """Every UAV's observation of the current state, A = B * N rows in (run, UAV) order."""
    s, cfg = world.state, world.config
    n, r = cfg.n_uavs, cfg.sensing_range
    uav_ids = within(s.uav_pos, s.uav_pos, r)                                    # (A, M)
    uav_ids[uav_ids == np.tile(np.arange(n), world.batch)[:, None]] = EMPTY     # never the UAV itself
    target_ids = within(s.uav_pos, s.target_pos, r)                              # (A, K)
    run = np.repeat(np.arange(world.batch), n)[:, None]
    target_values = np.where(target_ids != EMPTY, world.target_values[target_ids], 0.0)
    return Observation(
        phase=phase, step=s.step, episode=np.repeat(s.episode, n), own_pos=s.uav_pos.reshape(-1, 2).copy(),
        uav_ids=uav_ids, uav_pos=s.uav_pos[run, uav_ids], target_ids=target_ids,
        target_pos=s.target_pos[run, target_ids], target_values=target_values,
    )


LISTED = ("episode", "own_pos", "uav_ids", "uav_pos", "target_ids", "target_pos", "target_values")
"""The fields of a listing, in the order of the Sensors message's own (after phase and mode)."""


def listings(world: World) -> list[tuple[Any, ...]]:
    """What each UAV's sensor message carries of the world's current state (one run): the fields of LISTED in
    order, as plain Python values, the peers and targets `observe` lists (the same sets from the same neighbour
    query, the same floats), made from the query's lists with no padded arrays between: the world's per-UAV cost
    per phase is a few list operations."""
    if world.batch != 1:
        raise ValueError(f"listings are of one run; this world holds {world.batch}")
    s, r = world.state, world.config.sensing_range
    peers = within_lists(s.uav_pos[0], s.uav_pos[0], r)
    sensed = within_lists(s.uav_pos[0], s.target_pos[0], r)
    own, targets, values = s.uav_pos[0].tolist(), s.target_pos[0].tolist(), world.target_values.tolist()
    episode = int(s.episode[0])
    out = []
    for k, (me, near, seen) in enumerate(zip(own, peers, sensed)):
        near = [j for j in near if j != k]                      # never the UAV itself
        out.append((episode, me, near, [own[j] for j in near], seen, [targets[j] for j in seen],
                    [values[j] for j in seen]))
    return out


def ground_truth(world: World, scenario: Scenario, aims: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Tracked sets (B, N, T) and rewards (B, N) when UAV k of run b aims at target index aims[b, k].

    A UAV whose aim is EMPTY (no aim this cycle) tracks nothing and gets no reward.
    """
    s, w, m = world.state, scenario.world, scenario.model
    b, n, t = world.batch, w.n_uavs, w.n_targets
    in_range = within(s.uav_pos, s.target_pos, w.camera_range)                                # (A, K)
    run = np.repeat(np.arange(b), n)[:, None]
    own = s.uav_pos.reshape(-1, 1, 2)
    aim_pos = s.target_pos[run, np.maximum(aims.reshape(-1, 1), 0)]                          # (A, 1, 2)
    points = s.target_pos[run, in_range]                                                      # (A, K, 2)
    seen = fov_sets(own[:, 0], aim_pos, points, w.half_fov_rad, w.camera_range)[:, 0]
    seen &= (in_range != EMPTY) & (aims.reshape(-1, 1) != EMPTY)
    tracked = by_index(seen, in_range, t).reshape(b, n, t)
    counts = tracked.sum(axis=1)                                                             # (B, T) M_n
    multiplicity = counts[run, in_range]
    rewards = reward(seen, distances(own[:, 0], points), world.target_values[in_range], multiplicity,
                     m.d_floor, m.reward_exponent)
    return tracked, rewards.reshape(b, n)
