"""What a policy decides from and how it answers: the one interface the environment's teams and the agent nodes
share, so a policy trained on `prl.env` flies as distributed agents unchanged.

A policy decides for B UAVs at once (an agent host batches the UAVs it carries; the env gives the whole team):

    class MyPolicy:
        def act(self, decision: Decision) -> np.ndarray:      # (B,) actions, one per row of the decision
            ...

and may have any of these hooks (each called only if the policy has it):

- `reset(uavs, seed, mode)`: before its first decision and when the mission's phase changes (`mode` "train",
  then "test"), for the UAV ids `uavs` it decides for, with the run's seed (for its own generators);
- `learn(uavs, rewards)`: after each cycle, each UAV's share of the common reward (B,), as the env's align step
  gives it;
- `state() -> dict` and `load(state)`: its learned state as JSON-able data (`prl up --policy-state FILE`);
- `check_scenario(scenario)`: once it is made and its state loaded, with the mission's scenario; raising (naming
  what does not fit) refuses the mission before it starts.

Actions are `prl.env`'s: 0..7 the moves (action i flies to angle 2 pi i / 8 from +x on the circle of
`model.move_step`, clamped into the arena; `Decision.candidates` holds the destinations), 8 + j aims at the target
in slot j, and 8 + K (`aim_nothing(K)`) aims at nothing: the one valid align action of a UAV that senses no target,
so no mask is ever all zero. An action outside `action_mask`, or a policy that raises, holds the UAV still or aims
at nothing, and is counted (`policy_errors`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from common.geometry import N_MOVES
from common.observation import ALIGN, MOVE, Observation


@dataclass(frozen=True)
class Decision:
    """One phase's decision of B UAVs: exactly what `prl.env` gives them, plus the full-precision sensing."""

    uavs: np.ndarray            # (B,) the UAVs' ids, 1..N
    phase: str                  # "move" or "align"
    step: int                   # the cycle (0-based)
    observation: np.ndarray     # (B, D) float32: prl.env's "observation" of each UAV
    action_mask: np.ndarray     # (B, 8 + K + 1) int8: prl.env's "action_mask"
    sensed: Observation         # the same sensing at full precision (row b is UAV uavs[b]'s own sensor message)
    candidates: np.ndarray      # (B, 8, 2) where each move action flies
    announced: np.ndarray       # (B, K) per target slot: the peers whose last beacons (of the previous cycle,
                                # heard within link.comm_range) announce that target in their tracked sets


class Policy(Protocol):
    def act(self, decision: Decision) -> np.ndarray: ...


def flat_observations(obs: Observation, charges: np.ndarray, k_slots: int, m_slots: int) -> np.ndarray:
    """(A, 3 + 4 K + 4 M) float32: own x, y; the phase (0 move, 1 align); per target slot (dx, dy, value, sensed);
    per peer slot (dx, dy, charge, sensed); slots in ascending target / peer index, then zeros."""
    own, n = obs.own_pos, obs.size
    targets = np.zeros((n, k_slots, 4))
    width = min(obs.target_ids.shape[1], k_slots)
    seen = obs.target_seen[:, :width]
    targets[:, :width, :2] = np.where(seen[..., None], obs.target_pos[:, :width] - own[:, None], 0.0)
    targets[:, :width, 2] = obs.target_values[:, :width]
    targets[:, :width, 3] = seen
    peers = np.zeros((n, m_slots, 4))
    width = min(obs.uav_ids.shape[1], m_slots)
    seen = obs.uav_seen[:, :width]
    peers[:, :width, :2] = np.where(seen[..., None], obs.uav_pos[:, :width] - own[:, None], 0.0)
    peers[:, :width, 2] = np.where(seen, charges[np.maximum(obs.uav_ids[:, :width], 0)], 0.0)
    peers[:, :width, 3] = seen
    phase = np.full((n, 1), float(obs.phase == ALIGN))
    flat = np.concatenate([own, phase, targets.reshape(n, -1), peers.reshape(n, -1)], axis=1)
    return flat.astype(np.float32)


def aim_nothing(k_slots: int) -> int:
    """The align action that aims the camera at nothing, after the 8 moves and the K target slots."""
    return N_MOVES + k_slots


def action_masks(obs: Observation, k_slots: int) -> np.ndarray:
    """(A, 8 + K + 1) int8: the 8 moves in the move phase; in the align phase the sensed target slots, or aiming at
    nothing for a UAV that senses none (never a row of zeros)."""
    mask = np.zeros((obs.size, N_MOVES + k_slots + 1), dtype=np.int8)
    if obs.phase == MOVE:
        mask[:, :N_MOVES] = 1
    else:
        width = min(obs.target_ids.shape[1], k_slots)
        mask[:, N_MOVES:N_MOVES + width] = obs.target_seen[:, :width]
        mask[:, aim_nothing(k_slots)] = ~mask[:, N_MOVES:N_MOVES + width].any(axis=1)
    return mask
