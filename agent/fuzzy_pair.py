"""The two co-evolving policies of a UAV (motion and sensor allocation) with their common reward.

`PolicyPair` holds A UAVs' policies side by side (A = 1 in an agent node; many UAVs of many runs in
the in-process runner), so the same code is the single model everywhere. One cycle, as in the
paper's "overall learning procedure":

1. `decide_move`: score the 8 candidate locations with the motion rule base (x1 target potential,
   x2 UAV potential), finish the previous cycle's TD update of the motion policy, pick a location.
2. `decide_align`: at the new location, score every target with the sensor rule base (s1 potential
   of the targets in the camera cone aimed at it, s2 UAV potential near it; or, with
   `model.sensor_peers = "announced"`, s2 the peers whose last beacons announce it), finish the
   previous cycle's TD update of the sensor policy, pick the target to align the camera with.
3. `end_cycle`: `receive_reward` — from the own tracked set and how many peers announce each of its
   targets (M_n), compute the common reward that both policies learn from in the next cycle's
   updates — then decay the exploration probability ε (while learning). The same beacons, counted
   by target, are the next align's announcements.

Targets and peers come in the observation's slots (what the UAV senses); empty slots are never
chosen and contribute nothing, so a UAV's decisions do not depend on how its row was padded.
"""

from __future__ import annotations

import copy
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from agent.fuzzy import Labels, firing_strengths
from agent.learner import TDLambda
from common.config import Scenario
from common.geometry import (
    N_MOVES,
    candidate_points,
    distances,
    fov_sets,
    ordered_sum,
    potential,
    reward,
    squared_distances,
)
from common.observation import ALIGN, EMPTY, MOVE, Observation, by_index, slot_counts

FeatureHook = Callable[[str, np.ndarray, np.ndarray], None]
"""Called with (policy name, first inputs, second inputs) of every valid candidate scored; for calibration."""

NOISE_PER_CYCLE = 6  # 3 per phase (move, align): explore?, random action, tie-break
ROW_STATE = ("lam", "epsilon", "last_reward", "aim", "_noise", "move_choice", "announced")
SLOT_STATE = {"target_ids": EMPTY, "tracked": False, "_target_dist": 0.0, "_target_values": 0.0}
"""The per-UAV arrays of a PolicyPair: one value per UAV, and one per target slot of the last align phase (rows
padded to the widest with slots that contribute nothing)."""


@dataclass(frozen=True)
class PolicyLabels:
    """The calibrated labels of both rule bases."""

    motion: Labels
    sensor: Labels


def select(values: np.ndarray, valid: np.ndarray, epsilon: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Epsilon-greedy choice among the valid candidates (A, C) from three uniforms per UAV (A, 3).

    With probability epsilon a uniformly random valid candidate, else the best one, ties broken uniformly.
    A UAV with no valid candidate gets slot 0.
    """
    best = np.where(valid, values, -np.inf).max(axis=-1, keepdims=True)
    ties = valid & (values == best)
    rank = (u[:, 2] * ties.sum(axis=-1)).astype(np.int64)
    greedy = (ties.cumsum(axis=-1) > rank[:, None]).argmax(axis=-1)
    count = valid.sum(axis=-1)
    explore_rank = np.minimum((u[:, 1] * count).astype(np.int64), count - 1)
    explore = (valid.cumsum(axis=-1) > explore_rank[:, None]).argmax(axis=-1)
    return np.where(u[:, 0] < epsilon, explore, greedy)


def tied(values: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """(A,) whether two or more valid candidates share the best value: a decision the values cannot make."""
    best = np.where(valid, values, -np.inf).max(axis=-1, keepdims=True)
    return (valid & (values == best)).sum(axis=-1) > 1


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
        self.announced = np.zeros((size, scenario.world.n_targets), dtype=np.int64)   # (A, T) by target, last beacons
        self.aim = np.full(size, EMPTY, dtype=np.int64)        # target index each camera is aligned with
        self.target_ids = np.full((size, 1), EMPTY, dtype=np.int64)  # the align phase's target slots
        self.tracked = np.zeros((size, 1), dtype=bool)         # (A, K) which slots the camera holds
        self._target_dist = np.zeros((size, 1))
        self._target_values = np.zeros((size, 1))
        self._noise = np.zeros((size, NOISE_PER_CYCLE))
        self.move_choice = np.zeros(size, dtype=np.int64)      # (A,) the candidate each UAV last moved to
        self.on_features: FeatureHook | None = None
        self.ties: dict[str, np.ndarray] | None = None     # per rule base and UAV, tied decisions (when counted)

    @property
    def size(self) -> int:
        return len(self.rngs)

    def take(self, rows: np.ndarray) -> PolicyPair:
        """The policies of `rows` alone, as a pair of their own (copies; `put` writes them back). An agent host
        decides for the UAVs that are ready with it, in one batch."""
        sub = copy.copy(self)
        sub.rngs = [self.rngs[i] for i in rows]
        for name in (*ROW_STATE, *SLOT_STATE):
            setattr(sub, name, getattr(self, name)[rows])
        sub.motion, sub.sensor = self.motion.take(rows), self.sensor.take(rows)
        sub.ties = None if self.ties is None else {name: count[rows] for name, count in self.ties.items()}
        return sub

    def put(self, rows: np.ndarray, sub: PolicyPair) -> None:
        """Write back the policies of `rows` that `take(rows)` (or a pair of len(rows) UAVs) holds."""
        for i, rng in zip(rows, sub.rngs):
            self.rngs[i] = rng
        for name in ROW_STATE:
            getattr(self, name)[rows] = getattr(sub, name)
        width = max(self.target_ids.shape[1], sub.target_ids.shape[1])
        for name, fill in SLOT_STATE.items():
            mine = _widen(getattr(self, name), width, fill)
            mine[rows] = _widen(getattr(sub, name), width, fill)
            setattr(self, name, mine)
        self.motion.put(rows, sub.motion)
        self.sensor.put(rows, sub.sensor)
        if self.ties is not None and sub.ties is not None:
            for name, count in sub.ties.items():
                self.ties[name][rows] = count

    def count_ties(self) -> None:
        """From now on, count each UAV's decisions whose best value was tied, per rule base (`ties`)."""
        self.ties = {"motion": np.zeros(self.size, dtype=np.int64), "sensor": np.zeros(self.size, dtype=np.int64)}

    def decide_move(self, obs: Observation) -> np.ndarray:
        """Phase 1: the location (A, 2) each UAV moves to."""
        assert obs.phase == MOVE
        w, m = self.scenario.world, self.scenario.model
        self._noise = np.stack([rng.random(NOISE_PER_CYCLE) for rng in self.rngs])
        candidates = candidate_points(obs.own_pos, m.move_step, w.arena_side, N_MOVES)
        x1 = potential(candidates, obs.target_pos, obs.target_values, m.d_floor)
        x2 = potential(candidates, obs.uav_pos, self._peer_charges(obs), m.d_floor)
        if self.on_features:
            self.on_features("motion", x1.ravel(), x2.ravel())
        phi = firing_strengths(x1, x2, self.labels.motion)
        valid = np.ones(x1.shape, dtype=bool)
        self.move_choice = self._learn_and_choose(self.motion, phi, valid, obs.episode, self._noise[:, 0:3])
        return candidates[np.arange(self.size), self.move_choice]

    def decide_align(self, obs: Observation) -> np.ndarray:
        """Phase 2: the target index (A,) each UAV aligns its camera with (EMPTY if it senses none); sets the
        tracked sets."""
        assert obs.phase == ALIGN
        w, m = self.scenario.world, self.scenario.model
        seen = obs.target_seen
        views = fov_sets(obs.own_pos, obs.target_pos, obs.target_pos, w.half_fov_rad, w.camera_range)
        views &= seen[:, None, :]
        d2 = squared_distances(obs.own_pos[:, None, :], obs.target_pos)[:, 0, :]
        closeness = obs.target_values / np.maximum(d2, m.d_floor * m.d_floor)
        s1 = ordered_sum(views * closeness[:, None, :])
        if m.sensor_peers == "announced":
            s2 = slot_counts(obs.target_ids, self.announced).astype(np.float64)
        else:
            s2 = potential(obs.target_pos, obs.uav_pos, self._peer_charges(obs), m.d_floor)
        if self.on_features:
            self.on_features("sensor", s1[seen], s2[seen])
        phi = np.where(seen[..., None], firing_strengths(s1, s2, self.labels.sensor), 0.0)
        choice = self._learn_and_choose(self.sensor, phi, seen, obs.episode, self._noise[:, 3:6])
        rows = np.arange(self.size)
        self.aim = obs.target_ids[rows, choice]
        self.target_ids = obs.target_ids
        self.tracked = views[rows, choice]
        self._target_dist = distances(obs.own_pos, obs.target_pos)
        self._target_values = obs.target_values
        return self.aim

    def tracked_targets(self, n_targets: int) -> np.ndarray:
        """The tracked sets as (A, n_targets) booleans by target index (what a beacon announces)."""
        return by_index(self.tracked, self.target_ids, n_targets)

    def receive_reward(self, peer_counts: np.ndarray) -> np.ndarray:
        """Phase 3: the common reward (A,) given how many heard peers announce each tracked slot's target (A, K),
        kept for the next decisions' TD updates."""
        m = self.scenario.model
        multiplicity = self.tracked.astype(np.int64) + peer_counts
        self.last_reward = reward(self.tracked, self._target_dist, self._target_values, multiplicity, m.d_floor,
                                  m.reward_exponent)
        return self.last_reward

    def end_cycle(self, peer_counts: np.ndarray, announced: np.ndarray | None = None) -> np.ndarray:
        """The end of a cycle: receive the reward (returned), then decay exploration while learning. `announced`
        (A, T): the same beacons counted by target, the next align's announcements (needed with
        `model.sensor_peers = "announced"` only)."""
        if announced is not None:
            self.announced = announced
        r = self.receive_reward(peer_counts)
        if self.learning:
            self.epsilon = self.epsilon * self.scenario.learning.epsilon_decay
        return r

    def _peer_charges(self, obs: Observation) -> np.ndarray:
        return np.where(obs.uav_seen, self.charges[obs.uav_ids], 0.0)

    def _learn_and_choose(self, learner: TDLambda, phi: np.ndarray, valid: np.ndarray, episode: np.ndarray,
                          u: np.ndarray) -> np.ndarray:
        values = learner.values(phi)
        if self.learning:
            lc = self.scenario.learning
            new_episode = learner.pending & (episode != learner.episode)
            best = np.where(valid.any(axis=-1), np.where(valid, values, -np.inf).max(axis=-1), 0.0)
            learner.update(self.last_reward, best, lc.alpha, lc.gamma, self.lam)
            learner.reset_traces(new_episode)
            values = learner.values(phi)
            epsilon = self.epsilon
        else:
            epsilon = np.zeros(self.size)
        if self.ties is not None:
            self.ties["motion" if learner is self.motion else "sensor"] += tied(values, valid)
        choice = select(values, valid, epsilon, u)
        learner.remember(phi[np.arange(self.size), choice], episode)
        return choice


def _widen(slots: np.ndarray, width: int, fill: object) -> np.ndarray:
    """`slots` (A, K) padded on the right with `fill` to (A, width)."""
    if slots.shape[1] == width:
        return slots
    return np.concatenate([slots, np.full((slots.shape[0], width - slots.shape[1]), fill, dtype=slots.dtype)], axis=1)
