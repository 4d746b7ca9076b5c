"""Policies over the environment's decisions (world/env.py), to measure the learned team against.

Each policy is told the env and a seed on `reset` and returns every live agent's action on `act`:

- `RandomTeam`: uniform over the valid actions. It draws exactly what an all-zero-q fuzzy team draws (same
  generators, same tie-breaking code), so on Table 1's test placements it equals the "before learning" column.
- `GreedyTeam`: decentralised, no learning, on what each UAV senses and its peers' last beacons. Align: the target
  whose camera cone maximises the UAV's own reward share, sum over the cone of V_n / ((1 + A_n) max(d_n, d_floor)^p)
  with A_n the peers announcing n in their last beacons. Move: the candidate location where that best aim's
  share is largest. (Subtracting a multiple of the peer potential x2 there, weights 0.002-0.1, changed
  nothing beyond noise: paper 16.3-16.7, team10 8.0-8.4 over 10 seeds.)
- `OracleTeam`: centralised, sees the whole world. It assigns UAVs to distinct targets by an optimal assignment
  on V_n / max(d, d_floor)^p (`scipy.optimize.linear_sum_assignment`; targets are repeated when UAVs outnumber
  them), moves each UAV to the candidate nearest its target and aims at it. A reference, not a proven optimum.
- `FuzzyTeam`: our own PolicyPair team (the paper's method) driven through the env; learning or greedy.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np
from scipy.optimize import linear_sum_assignment

from agent.policy import NOISE_PER_CYCLE, PolicyLabels, PolicyPair, select
from common.geometry import N_MOVES, candidate_points, distances, fov_sets, ordered_sum
from common.observation import ALIGN, EMPTY, MOVE, Observation
from common.rng import make_rng
from prl.experiments.runner import peer_counts
from world.env import UavParallelEnv, agent_name


class Team(Protocol):
    name: str

    def reset(self, env: UavParallelEnv, seed: int) -> None: ...

    def act(self, env: UavParallelEnv) -> dict[str, int]: ...


def _actions(env: UavParallelEnv, slots: np.ndarray) -> dict[str, int]:
    """Actions from per-UAV choices: move indices in the move phase, target slots in the align phase."""
    offset = 0 if env.phase == MOVE else N_MOVES
    return {agent_name(k): int(slots[k - 1]) + offset for k in range(1, env.n + 1) if agent_name(k) in env.agents}


class RandomTeam:
    name = "random"

    def reset(self, env: UavParallelEnv, seed: int) -> None:
        self.rngs = [make_rng(seed, "test-agent", k) for k in range(1, env.n + 1)]
        self.noise = np.zeros((env.n, NOISE_PER_CYCLE))

    def act(self, env: UavParallelEnv) -> dict[str, int]:
        obs = env.sensed()
        if obs.phase == MOVE:
            self.noise = np.stack([rng.random(NOISE_PER_CYCLE) for rng in self.rngs])
            valid = np.ones((env.n, N_MOVES), dtype=bool)
            return _actions(env, select(np.zeros(valid.shape), valid, np.zeros(env.n), self.noise[:, 0:3]))
        seen = obs.target_seen
        return _actions(env, select(np.zeros(seen.shape), seen, np.zeros(env.n), self.noise[:, 3:6]))


def cone_shares(own: np.ndarray, obs: Observation, announced: np.ndarray, d_floor: float, exponent: float,
                half_fov: float, camera_range: float) -> np.ndarray:
    """(..., K) the reward share a UAV at `own` (..., 2) would get aiming at each sensed target slot of `obs`'s
    rows, if peers keep announcing what they did (`announced` (A, K) peer counts); -inf for an empty slot."""
    seen = obs.target_seen                                                           # (A, K)
    pts = obs.target_pos                                                             # (A, K, 2)
    shape = own.shape[:-1]
    extra = len(shape) - 1                                                           # candidate axes
    expand = (slice(None),) + (None,) * extra
    views = fov_sets(own, pts[expand], pts[expand], half_fov, camera_range)          # (..., K aims, K points)
    d = distances(own, pts[expand])                                                  # (..., K)
    share = obs.target_values[expand] / ((1.0 + announced[expand]) * np.maximum(d, d_floor) ** exponent)
    share = np.where(seen[expand], share, 0.0)
    total = ordered_sum(np.where(views & seen[expand][..., None, :], share[..., None, :], 0.0))
    return np.where(seen[expand], total, -np.inf)


class GreedyTeam:
    name = "greedy"

    def reset(self, env: UavParallelEnv, seed: int) -> None:
        self.s = env.scenario

    def _announced(self, env: UavParallelEnv, obs: Observation) -> np.ndarray:
        """(N, K) how many peers announced each sensed target in their last beacons (heard within comm range)."""
        tracked = env.tracked_by_target()                                            # (N, T) last cycle's
        heard = distances(obs.own_pos, obs.own_pos[None]) <= self.s.link.comm_range           # (N, N)
        np.fill_diagonal(heard, False)
        counts = heard.astype(np.int64) @ tracked.astype(np.int64)                   # (N, T)
        ids = np.maximum(obs.target_ids, 0)
        return np.where(obs.target_seen, np.take_along_axis(counts, ids, axis=1), 0)

    def act(self, env: UavParallelEnv) -> dict[str, int]:
        w, m = self.s.world, self.s.model
        obs = env.sensed()
        announced = self._announced(env, obs)
        args = (m.d_floor, m.reward_exponent, w.half_fov_rad, w.camera_range)
        if obs.phase == ALIGN:
            shares = cone_shares(obs.own_pos, obs, announced, *args)
            return _actions(env, shares.argmax(axis=-1))
        candidates = candidate_points(obs.own_pos, m.move_step, w.arena_side, N_MOVES)    # (N, 8, 2)
        best = cone_shares(candidates, obs, announced, *args).max(axis=-1)               # (N, 8)
        best = np.where(np.isfinite(best), best, 0.0)
        return _actions(env, best.argmax(axis=-1))


class OracleTeam:
    name = "oracle"

    def reset(self, env: UavParallelEnv, seed: int) -> None:
        self.s = env.scenario
        self.assigned = np.zeros(env.n, dtype=np.int64)

    def act(self, env: UavParallelEnv) -> dict[str, int]:
        m = self.s.model
        obs = env.sensed()
        if obs.phase == MOVE:
            uav_pos, target_pos, values = env.arena()
            repeat = -(-env.n // len(values))
            d = distances(uav_pos, np.tile(target_pos, (repeat, 1))[None])                        # (N, T * repeat)
            worth = np.tile(values, repeat) / np.maximum(d, m.d_floor) ** m.reward_exponent
            rows, cols = linear_sum_assignment(-worth)
            self.assigned[rows] = cols % len(values)
            goal = target_pos[self.assigned]
            return _actions(env, distances(goal, env.candidates()).argmin(axis=-1))
        slots = np.argmax(obs.target_ids == self.assigned[:, None], axis=-1)
        held = (obs.target_ids == self.assigned[:, None]).any(axis=-1)
        fallback = np.argmax(obs.target_seen, axis=-1)            # the target it is assigned is not sensed
        return _actions(env, np.where(held, slots, fallback))


class FuzzyTeam:
    """Our fuzzy team through the env, as `prl train` runs it: learning with exploration (`test=False`, the
    training generators), or greedy with given q-values on the test generators (`test=True`)."""

    def __init__(self, labels: PolicyLabels, lam: float, test: bool = False,
                 q: tuple[np.ndarray, np.ndarray] | None = None):
        self.labels, self.lam, self.test, self.q = labels, lam, test, q
        self.name = f"learned (lambda={lam:g})"

    def reset(self, env: UavParallelEnv, seed: int) -> None:
        n = env.n
        role = "test-agent" if self.test else "agent"
        self.pair = PolicyPair(env.scenario, self.labels, np.full(n, 0.0 if self.test else self.lam),
                               [make_rng(seed, role, k) for k in range(1, n + 1)])
        self.pair.learning = not self.test
        if self.q is not None:
            self.pair.motion.q, self.pair.sensor.q = (np.array(q, dtype=float) for q in self.q)
        self.rewards: list[np.ndarray] = []      # the team's own reward of every cycle (N,)
        lossy = env.scenario.link.beacon_heard_probability() < 1      # beacons lost as the runner loses them
        self.link_rngs = [make_rng(seed, "test-link" if self.test else "link")] if lossy else None

    def act(self, env: UavParallelEnv) -> dict[str, int]:
        obs, p = env.sensed(), self.pair
        if obs.phase == MOVE:
            p.decide_move(obs)
            return _actions(env, p.move_choice)
        aims = p.decide_align(obs)
        self.rewards.append(p.end_cycle(peer_counts(p, env.scenario, 1, env.n, obs.own_pos[None], self.link_rngs)))
        slots = np.argmax(obs.target_ids == aims[:, None], axis=-1)
        return {agent: (int(slots[i]) + N_MOVES if aims[i] != EMPTY else 0)
                for i, agent in enumerate(env.possible_agents) if agent in env.agents}


def run_episode(env: UavParallelEnv, team: Team, seed: int, placement: str = "train"
                ) -> tuple[np.ndarray, np.ndarray]:
    """One episode of `team`: the rewards (cycles, N) and tracked sets (cycles, N, T) of every cycle."""
    env.reset(seed=seed, options={"placement": placement})
    team.reset(env, seed)
    rewards, tracked = [], []
    while env.agents:
        _, step_rewards, _, _, _ = env.step(team.act(env))
        if env.phase == MOVE:                      # an align step just closed a cycle
            rewards.append([step_rewards.get(a, 0.0) for a in env.possible_agents])
            tracked.append(env.tracked_by_target())
    return np.array(rewards), np.array(tracked)
