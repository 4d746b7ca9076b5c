"""Simulated sensors (GPS, laser range finder, colour camera) and the world's ground truth.

`observe` gives every UAV of every run its observation, stacked along the leading axis in the
order (run, UAV); `ground_truth` computes what each UAV's camera really holds and its reward, for
the world-state message and for checking the agents' own reward computation.
"""

from __future__ import annotations

import numpy as np

from common.config import Scenario
from common.geometry import distances, fov_sets, reward
from common.observation import Observation
from world.dynamics import World


def observe(world: World, phase: str) -> Observation:
    """Every UAV's observation of the current state, A = B * N slots in (run, UAV) order."""
    s, n, t = world.state, world.config.n_uavs, world.config.n_targets
    b = world.batch
    uav_pos = np.repeat(s.uav_pos, n, axis=0)                         # (B*N, N, 2)
    seen = np.tile(~np.eye(n, dtype=bool), (b, 1))                    # own slot False
    target_pos = np.repeat(s.target_pos, n, axis=0)
    return Observation(
        phase=phase, step=s.step, episode=np.repeat(s.episode, n),
        own_pos=s.uav_pos.reshape(b * n, 2).copy(), uav_pos=uav_pos, uav_seen=seen,
        target_pos=target_pos, target_values=np.broadcast_to(world.target_values, (b * n, t)).copy(),
    )


def ground_truth(world: World, scenario: Scenario, aims: np.ndarray,
                 active: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Tracked sets (B, N, T) and rewards (B, N) when UAV k of run b aims at target aims[b, k].

    UAVs where `active` (B, N) is False (no aim this cycle) track nothing and get no reward.
    """
    s, w, m = world.state, scenario.world, scenario.model
    aim_pos = np.take_along_axis(s.target_pos, aims[..., None].repeat(2, axis=-1), axis=1)  # (B, N, 2)
    targets = s.target_pos[:, None, :, :]                                                    # (B, 1, T, 2)
    tracked = fov_sets(s.uav_pos, aim_pos[..., None, :], targets, w.half_fov_rad, w.camera_range)[..., 0, :]
    if active is not None:
        tracked = tracked & active[..., None]
    multiplicity = np.broadcast_to(tracked.sum(axis=1, keepdims=True), tracked.shape)
    rewards = reward(tracked, distances(s.uav_pos, targets), world.target_values, multiplicity,
                     m.d_floor, m.reward_exponent)
    return tracked, rewards
