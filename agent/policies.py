"""The built-in policies other than our fuzzy learner, and how a policy is made from its name.

- `RandomPolicy`: uniform over the valid actions, drawing exactly what an all-zero-q fuzzy team draws (per UAV
  generators `agent` / `test-agent`, the same tie-breaking code).
- `GreedyPolicy`: decentralised, no learning, on what each UAV senses and its peers' last beacons. Align: the
  target whose camera cone maximises the UAV's own reward share, sum over the cone of V_n / ((1 + A_n)
  max(d_n, d_floor)^p), A_n the peers announcing n in their last beacons. Move: the candidate where that best
  share is largest.
- `module:Class`: an outside class, made with no arguments and given its saved state (`load`) if there is one.

`fuzzy` is not made here: it is the agent node's own learner (agent.fuzzy_pair.PolicyPair), with its checkpoints and
its Learning messages. The oracle baseline needs the whole world, which no UAV has, so it is not a policy.
"""

from __future__ import annotations

import importlib
import json
from pathlib import Path
from typing import Any

import numpy as np

from agent.fuzzy_pair import NOISE_PER_CYCLE, select
from common.config import Scenario
from common.decision import Decision, Policy, aim_nothing
from common.errors import PrlError, ScenarioError
from common.geometry import N_MOVES, distances, fov_sets, ordered_sum
from common.keys import uav_spec
from common.observation import ALIGN, MOVE, Observation
from common.policy_spec import check_policy_state, team_policies
from common.rng import make_rng


class PolicyError(PrlError):
    """A policy that cannot be made: an unknown name, an outside class that does not import, a state that does
    not load."""


class RandomPolicy:
    def __init__(self, seed: int = 0) -> None:
        self.seed = seed
        self.rngs: dict[int, np.random.Generator] = {}
        self.noise: dict[int, np.ndarray] = {}

    def reset(self, uavs: list[int], seed: int, mode: str) -> None:
        role = "test-agent" if mode == "test" else "agent"
        self.seed = seed
        for k in uavs:
            self.rngs[k] = make_rng(seed, role, k)

    def act(self, decision: Decision) -> np.ndarray:
        ks = decision.uavs.tolist()
        for k in ks:
            if k not in self.rngs:
                self.rngs[k] = make_rng(self.seed, "agent", k)
        if decision.phase == MOVE:
            self.noise.update({k: self.rngs[k].random(NOISE_PER_CYCLE) for k in ks})
        noise = np.stack([self.noise.get(k, np.zeros(NOISE_PER_CYCLE)) for k in ks])
        valid = decision.action_mask.astype(bool)
        if decision.phase == MOVE:
            valid = valid[:, :N_MOVES]
            return select(np.zeros(valid.shape), valid, np.zeros(len(ks)), noise[:, 0:3])
        valid = valid[:, N_MOVES:]
        return select(np.zeros(valid.shape), valid, np.zeros(len(ks)), noise[:, 3:6]) + N_MOVES


def cone_shares(own: np.ndarray, obs: Observation, announced: np.ndarray, d_floor: float, exponent: float,
                half_fov: float, camera_range: float) -> np.ndarray:
    """(..., K) the reward share a UAV at `own` (..., 2) would get aiming at each sensed target slot of `obs`'s
    rows, if peers keep announcing what they did (`announced` (A, K) peer counts); -inf for an empty slot."""
    return cone_totals(cone_views(own, obs, half_fov, camera_range), own, obs, announced, d_floor, exponent)


def cone_views(own: np.ndarray, obs: Observation, half_fov: float, camera_range: float) -> np.ndarray:
    """(..., K aims, K points) which sensed targets a camera at `own` (..., 2) sees aimed at each target slot."""
    pts = obs.target_pos[(slice(None),) + (None,) * (own.ndim - 2)]
    return fov_sets(own, pts, pts, half_fov, camera_range)


def cone_totals(views: np.ndarray, own: np.ndarray, obs: Observation, announced: np.ndarray, d_floor: float,
                exponent: float) -> np.ndarray:
    """`cone_shares` from the cones `views` (`cone_views`), so several announcements share one cone computation."""
    expand = (slice(None),) + (None,) * (own.ndim - 2)                              # candidate axes
    seen = obs.target_seen[expand]
    d = distances(own, obs.target_pos[expand])                                       # (..., K)
    share = obs.target_values[expand] / ((1.0 + announced[expand]) * np.maximum(d, d_floor) ** exponent)
    share = np.where(seen, share, 0.0)
    total = ordered_sum(np.where(views & seen[..., None, :], share[..., None, :], 0.0))
    return np.where(seen, total, -np.inf)


class GreedyPolicy:
    def __init__(self, scenario: Scenario):
        w, m = scenario.world, scenario.model
        self.args = (m.d_floor, m.reward_exponent, w.half_fov_rad, w.camera_range)

    def act(self, decision: Decision) -> np.ndarray:
        obs = decision.sensed
        k = obs.target_ids.shape[1]
        announced = decision.announced[:, :k]
        if obs.phase == ALIGN:
            shares = cone_shares(obs.own_pos, obs, announced, *self.args)
            nothing = aim_nothing(decision.action_mask.shape[1] - N_MOVES - 1)
            return np.where(obs.target_seen.any(axis=-1), shares.argmax(axis=-1) + N_MOVES, nothing)
        best = cone_shares(decision.candidates, obs, announced, *self.args).max(axis=-1)        # (B, 8)
        return np.where(np.isfinite(best), best, 0.0).argmax(axis=-1)


def make_policy(name: str, scenario: Scenario, state_file: Path | None = None) -> Policy:
    """The policy `name` (random, greedy or module:Class) for `scenario`, with its saved state from `state_file`
    (an outside class's `load`), checked against the scenario (its `check_scenario`); PolicyError naming what does
    not fit."""
    if name == "random":
        made: Any = RandomPolicy(scenario.run.seed)
    elif name == "greedy":
        made = GreedyPolicy(scenario)
    elif ":" in name:
        module, _, cls = name.partition(":")
        try:
            made = getattr(importlib.import_module(module), cls)()
        except (ImportError, AttributeError) as exc:
            raise PolicyError(f"policy {name}: cannot import it ({exc})") from None
        if not callable(getattr(made, "act", None)):
            raise PolicyError(f"policy {name}: has no act(decision) method")
    else:
        raise PolicyError(f"policy {name}: not a policy made here (random, greedy or module:Class)")
    if state_file is not None:
        if not callable(getattr(made, "load", None)):
            raise PolicyError(f"--policy-state {state_file}: policy {name} has no load(state) method")
        try:
            state = json.loads(Path(state_file).read_text())
        except (OSError, ValueError) as exc:
            raise PolicyError(f"--policy-state {state_file}: cannot read it ({exc})") from None
        try:
            made.load(state)
        except Exception as exc:    # an outside class's own failure: bad input to this run, named
            raise PolicyError(f"--policy-state {state_file}: policy {name} cannot load it "
                              f"({type(exc).__name__}: {exc})") from None
    check = getattr(made, "check_scenario", None)
    if callable(check):
        try:
            check(scenario)
        except Exception as exc:    # the policy refuses this mission: bad input, named
            raise PolicyError(f"policy {name}" + (f" (--policy-state {state_file})" if state_file else "")
                              + f" does not fit scenario {scenario.name}: {exc}") from None
    return made


def policy_of_process(scenario: Scenario, uavs: list[int], state_file: Path | None = None) -> Policy | None:
    """The policy the UAVs `uavs` of one process fly, by the team's plan (`run.policies`), made; None for the fuzzy
    learner. Refuses (ScenarioError) UAVs of several policies in one process, and a state file for a policy that
    loads none (the fuzzy learner's state is its checkpoint; random and greedy have none)."""
    by_uav = team_policies(scenario.run.policies, scenario.world.n_uavs)
    names = sorted({by_uav[k] for k in uavs})
    if len(names) > 1:
        raise ScenarioError(f"--uav {uav_spec(uavs)}: these UAVs fly {', '.join(names)} (run.policies "
                            f"{scenario.run.policies}); one process hosts UAVs of one policy")
    name = names[0]
    if state_file is not None and ":" not in name:
        raise ScenarioError(f"--policy-state {state_file}: UAV {uav_spec(uavs)} flies {name}, which loads no state"
                            + (" (its state is its checkpoint, --checkpoint-dir)" if name == "fuzzy" else ""))
    return None if name == "fuzzy" else make_policy(name, scenario, state_file)


def check_team(scenario: Scenario, state_file: Path | None = None) -> None:
    """Make every outside policy of the team's plan once, with `state_file`, so a mission that could not start one
    is refused (PolicyError, ScenarioError) before any process starts."""
    check_policy_state(scenario.run.policies, scenario.world.n_uavs, state_file)
    for name in sorted(set(team_policies(scenario.run.policies, scenario.world.n_uavs).values())):
        if ":" in name:
            make_policy(name, scenario, state_file)
