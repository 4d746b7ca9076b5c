"""The two co-evolving policies of a UAV (motion and sensor allocation) with their common reward.

`PolicyPair` holds A UAVs' policies side by side (A = 1 in an agent node; many UAVs of many runs in
the in-process runner), so the same code is the single model everywhere. One cycle, as in the
paper's "overall learning procedure":

1. `decide_move`: score the 8 candidate locations with the motion rule base (x1 target potential,
   x2 UAV potential), finish the previous cycle's TD update of the motion policy, pick a location.
2. `decide_align`: at the new location, score every target with the sensor rule base (s1 potential
   of the targets in the camera cone aimed at it, s2 UAV potential near it), finish the previous
   cycle's TD update of the sensor policy, pick the target to align the camera with.
3. `receive_reward`: from the own tracked set and the peers' announced tracked sets (M_n), compute
   the common reward that both policies learn from in the next cycle's updates.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from agent.fuzzy import Labels, firing_strengths
from agent.learner import TDLambda
from common.config import Scenario
from common.geometry import (
    candidate_points,
    distances,
    fov_sets,
    potential,
    reward,
    squared_distances,
)
from common.observation import ALIGN, MOVE, Observation

FeatureHook = Callable[[str, np.ndarray, np.ndarray], None]
"""Called with (policy name, first input, second input) for every candidate scored; for calibration."""

N_MOVES = 8
NOISE_PER_CYCLE = 6  # per phase: explore?, random action, tie-break


@dataclass(frozen=True)
class PolicyLabels:
    """The calibrated labels of both rule bases."""

    motion: Labels
    sensor: Labels


def select(values: np.ndarray, epsilon: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Epsilon-greedy choice over candidates (A, C) from three uniforms per UAV (A, 3).

    With probability epsilon a uniformly random candidate, else the best one, ties broken uniformly.
    """
    count = values.shape[-1]
    ties = values == values.max(axis=-1, keepdims=True)
    rank = (u[:, 2] * ties.sum(axis=-1)).astype(np.int64)
    greedy = (ties.cumsum(axis=-1) > rank[:, None]).argmax(axis=-1)
    explore = np.minimum((u[:, 1] * count).astype(np.int64), count - 1)
    return np.where(u[:, 0] < epsilon, explore, greedy)


class PolicyPair:
    """Motion and sensor policies of A UAVs, each with its own generator and TD(lambda) learners."""

    def __init__(self, scenario: Scenario, labels: PolicyLabels, lam: np.ndarray,
                 rngs: list[np.random.Generator]):
        self.scenario = scenario
        self.labels = labels
        self.lam = np.asarray(lam, dtype=float)
        self.rngs = rngs
        size = len(rngs)
        replacing = scenario.learning.traces == "replacing"
        self.motion = TDLambda(size, replacing)
        self.sensor = TDLambda(size, replacing)
        self.epsilon = np.full(size, scenario.learning.epsilon_start)
        self.learning = True
        self.charges = np.asarray(scenario.world.charges, dtype=float)
        self.last_reward = np.zeros(size)
        self.tracked = np.zeros((size, scenario.world.n_targets), dtype=bool)
        self.aim = np.zeros(size, dtype=np.int64)
        self._target_dist = np.zeros((size, scenario.world.n_targets))
        self._target_values = np.zeros((size, scenario.world.n_targets))
        self._noise = np.zeros((size, NOISE_PER_CYCLE))
        self.on_features: FeatureHook | None = None

    @property
    def size(self) -> int:
        return len(self.rngs)

    def decide_move(self, obs: Observation) -> np.ndarray:
        """Phase 1: the location (A, 2) each UAV moves to."""
        assert obs.phase == MOVE
        w, m = self.scenario.world, self.scenario.model
        self._noise = np.stack([rng.random(NOISE_PER_CYCLE) for rng in self.rngs])
        candidates = candidate_points(obs.own_pos, m.move_step, w.arena_side, N_MOVES)
        x1 = potential(candidates, obs.target_pos, obs.target_values, m.d_floor)
        x2 = potential(candidates, obs.uav_pos, self.charges * obs.uav_seen, m.d_floor)
        if self.on_features:
            self.on_features("motion", x1, x2)
        phi = firing_strengths(x1, x2, self.labels.motion)
        choice = self._learn_and_choose(self.motion, phi, obs.episode, self._noise[:, 0:3])
        return candidates[np.arange(self.size), choice]

    def decide_align(self, obs: Observation) -> np.ndarray:
        """Phase 2: the target index (A,) each UAV aligns its camera with; sets the tracked sets."""
        assert obs.phase == ALIGN
        w, m = self.scenario.world, self.scenario.model
        views = fov_sets(obs.own_pos, obs.target_pos, obs.target_pos, w.half_fov_rad, w.camera_range)
        d2 = squared_distances(obs.own_pos[:, None, :], obs.target_pos)[:, 0, :]
        closeness = obs.target_values / np.maximum(d2, m.d_floor * m.d_floor)
        s1 = (views * closeness[:, None, :]).sum(axis=-1)
        s2 = potential(obs.target_pos, obs.uav_pos, self.charges * obs.uav_seen, m.d_floor)
        if self.on_features:
            self.on_features("sensor", s1, s2)
        phi = firing_strengths(s1, s2, self.labels.sensor)
        choice = self._learn_and_choose(self.sensor, phi, obs.episode, self._noise[:, 3:6])
        self.aim = choice
        self.tracked = views[np.arange(self.size), choice]
        self._target_dist = distances(obs.own_pos, obs.target_pos)
        self._target_values = obs.target_values
        return choice

    def receive_reward(self, peer_tracked: np.ndarray, peer_heard: np.ndarray) -> np.ndarray:
        """Phase 3: the common reward (A,) from the own view and the peers' beacons (A, N, T), (A, N)."""
        m = self.scenario.model
        heard = peer_tracked & peer_heard[:, :, None]
        multiplicity = self.tracked.astype(np.int64) + heard.sum(axis=1)
        r = reward(self.tracked, self._target_dist, self._target_values, multiplicity, m.d_floor, m.reward_exponent)
        self.last_reward = r
        if self.learning:
            self.epsilon = self.epsilon * self.scenario.learning.epsilon_decay
        return r

    def _learn_and_choose(self, learner: TDLambda, phi: np.ndarray, episode: np.ndarray,
                          u: np.ndarray) -> np.ndarray:
        values = learner.values(phi)
        if self.learning:
            lc = self.scenario.learning
            new_episode = learner.pending & (episode != learner.episode)
            learner.update(self.last_reward, values.max(axis=-1), lc.alpha, lc.gamma, self.lam)
            learner.reset_traces(new_episode)
            values = learner.values(phi)
            epsilon = self.epsilon
        else:
            epsilon = np.zeros(self.size)
        choice = select(values, epsilon, u)
        learner.remember(phi[np.arange(self.size), choice], episode)
        return choice
