"""Policies over the environment's decisions (world/env.py), to measure the learned team against.

Each team is told the env and a seed on `reset` and returns every live agent's action on `act`:

- `PolicyTeam`: any policy of the policy interface (common/decision.py), the one agent nodes fly too
  (`prl up --policy`); `random_heuristic_team` and `greedy_heuristic_team` are the built-in random and greedy policies
  (agent/policies.py). Random draws exactly what an all-zero-q fuzzy team draws, so on Table 1's test placements
  it equals the "before learning" column. (For greedy, subtracting a multiple of the peer potential x2 at the
  candidate, weights 0.002-0.1, changed nothing beyond noise: paper 16.3-16.7, team10 8.0-8.4 over 10 seeds.)
- `OracleTeam`: centralised, sees the whole world. It assigns UAVs to distinct targets by an optimal assignment
  on V_n / max(d, d_floor)^p (`scipy.optimize.linear_sum_assignment`; targets are repeated when UAVs outnumber
  them), moves each UAV to the candidate nearest its target and aims at it. A reference, not a proven optimum.
- `FuzzyTeam`: our own PolicyPair team (the paper's method) driven through the env; learning or greedy.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np
from scipy.optimize import linear_sum_assignment

from agent.fuzzy_pair import PolicyLabels, PolicyPair
from agent.policies import make_policy
from common.decision import Policy, aim_nothing
from common.geometry import N_MOVES, distances
from common.observation import EMPTY, MOVE
from common.rng import make_rng
from prl.experiments.runner import peer_counts
from world.beacon_link import beacon_links
from world.env import UavParallelEnv, agent_name


class Team(Protocol):
    name: str

    def reset(self, env: UavParallelEnv, seed: int) -> None: ...

    def act(self, env: UavParallelEnv) -> dict[str, int]: ...


def _actions(env: UavParallelEnv, slots: np.ndarray) -> dict[str, int]:
    """Actions from per-UAV choices: move indices in the move phase, target slots in the align phase."""
    offset = 0 if env.phase == MOVE else N_MOVES
    return {agent_name(k): int(slots[k - 1]) + offset for k in range(1, env.n + 1) if agent_name(k) in env.agents}


class PolicyTeam:
    """Any policy of the policy interface (common/decision.py) deciding for the whole team through the env, as
    agent nodes run it: `reset(uavs, seed, mode)` at the episode's start, `act` on every step's decision, `learn`
    with each cycle's rewards."""

    def __init__(self, policy: Policy | str, name: str | None = None, mode: str = "test"):
        self.made_by, self.mode = policy, mode      # a built-in's name is made anew for each episode's scenario
        self.policy = policy
        self.name = name or (policy if isinstance(policy, str) else type(policy).__name__)

    def reset(self, env: UavParallelEnv, seed: int) -> None:
        if isinstance(self.made_by, str):
            self.policy = make_policy(self.made_by, env.scenario)
        self.uavs = list(range(1, env.n + 1))
        reset = getattr(self.policy, "reset", None)
        if callable(reset):
            reset(self.uavs, seed, self.mode)

    def act(self, env: UavParallelEnv) -> dict[str, int]:
        assert not isinstance(self.policy, str)       # reset made the built-in of that name
        actions = np.asarray(self.policy.act(env.decision()))
        return {agent_name(k): int(actions[k - 1]) for k in self.uavs if agent_name(k) in env.agents}

    def learn(self, rewards: np.ndarray) -> None:
        learn = getattr(self.policy, "learn", None)
        if callable(learn):
            learn(self.uavs, rewards)


def random_heuristic_team() -> PolicyTeam:
    """Uniform over the valid actions, on the test generators: Table 1's "before learning" team, draw for draw."""
    return PolicyTeam("random", "random")


def greedy_heuristic_team() -> PolicyTeam:
    """Decentralised, no learning: see agent/policies.py."""
    return PolicyTeam("greedy", "greedy")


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
        fallback = np.where(obs.target_seen.any(axis=-1), np.argmax(obs.target_seen, axis=-1),   # assigned one not
                            aim_nothing(env.k_slots) - N_MOVES)                                  # sensed; none: nothing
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
        self.link_rngs = beacon_links(env.scenario, [seed], "test" if self.test else "train")   # as the runner's

    def act(self, env: UavParallelEnv) -> dict[str, int]:
        obs, p = env.sensed(), self.pair
        if obs.phase == MOVE:
            p.decide_move(obs)
            return _actions(env, p.move_choice)
        aims = p.decide_align(obs)
        self.rewards.append(p.end_cycle(*peer_counts(p, env.scenario, 1, env.n, obs.own_pos[None], self.link_rngs)))
        slots = np.argmax(obs.target_ids == aims[:, None], axis=-1)
        return {agent: (int(slots[i]) + N_MOVES if aims[i] != EMPTY else aim_nothing(env.k_slots))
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
            if isinstance(team, PolicyTeam):
                team.learn(np.array(rewards[-1]))
    return np.array(rewards), np.array(tracked)
