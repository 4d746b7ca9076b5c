"""B worlds of one scenario stepped in one call, in numpy: the batched form of `prl.env` for training
(`prl.env.vector_env`).

Arrays, not dicts of agents. Env b, UAV k - 1 is row [b, k - 1] of everything:
- `reset(seed)` returns `(observations (B, N, D) float32, infos)`; `step(actions (B, N) int)` returns
  `(observations, rewards (B, N), terminations (B, N), truncations (B, N), infos)`.
- `infos["action_mask"]` (B, N, 8 + K + 1) int8 marks the valid actions (never a row of zeros);
  `infos["invalid_action"]` (B, N) the actions that were not; `infos["phase"]`, `infos["cycle"]`,
  `infos["rerandomized"]` (B,).
- `decision()` is the coming decision of all B x N UAVs as the policy interface gives it (common/decision.py; row
  b N + k - 1 is env b's UAV k), so a policy written for agent nodes is trained here unchanged.
- `state()` is the batched global state (B, state_dim) for centralised critics.

Spaces, actions, observations and rewards are one `prl.env` UAV's (`single_observation_space`,
`single_action_space`). Env b is seeded S + b, as Gymnasium's vector envs are; each then draws its later episodes'
seeds from its own stream exactly as a `prl.env` reset with no seed does, so env b of a vector equals a single
`prl.env` reset with seed S + b, episode after episode, bit for bit.

Autoreset (Gymnasium's "same-step" mode): every env's episode ends at the same step (they share `max_cycles`);
that step returns the next episode's first observations, with the last ones in `infos["final_observation"]` and
every truncation True.

In Gymnasium's and VMAS's batched multi-agent layout an observation is (num_envs, n_agents, obs_dim), as here;
TorchRL's `("agents", "observation")` key holds the same array with batch size (num_envs,).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import gymnasium
import numpy as np

from common.config import Scenario, apply_overrides, load_scenario
from common.decision import Decision, action_masks, aim_nothing, flat_observations
from common.errors import PrlError
from common.geometry import N_MOVES, candidate_points
from common.observation import ALIGN, EMPTY, MOVE, Observation, slot_counts
from common.rng import make_rng
from world.beacon_link import announcement_counts, beacon_links, beacons_arrived
from world.dynamics import World
from world.env import PLACEMENTS, EpisodeSeeds, InvalidActionError, UavParallelEnv, global_states
from world.sensors import ground_truth, observe

AUTORESET_MODE = "same-step"


class UavVectorEnv:
    """`num_envs` worlds of one scenario; see the module docstring."""

    metadata: dict[str, Any] = {"autoreset_mode": AUTORESET_MODE}

    def __init__(self, scenario: Scenario, num_envs: int, max_cycles: int | None = None, cycles: int | None = None,
                 strict: bool = False, placement: str = "train"):
        if num_envs < 1:
            raise PrlError(f"num_envs {num_envs}: must be at least 1")
        if placement not in PLACEMENTS:
            raise PrlError(f"placement={placement!r}: expected one of {sorted(PLACEMENTS)}")
        single = UavParallelEnv(scenario, max_cycles, strict=strict, cycles=cycles)
        self.scenario, self.num_envs, self.strict, self.placement = scenario, num_envs, strict, placement
        self.max_cycles, self.n, self.k_slots, self.m_slots = single.max_cycles, single.n, single.k_slots, single.m_slots
        self.charges = single.charges
        self.single_observation_space = single.flat_observation_space
        self.single_action_space = single.action_space(single.possible_agents[0])
        self.observation_space = gymnasium.spaces.Box(
            np.broadcast_to(self.single_observation_space.low, (num_envs, self.n, self.obs_dim)),
            np.broadcast_to(self.single_observation_space.high, (num_envs, self.n, self.obs_dim)), dtype=np.float32)
        self.action_space = gymnasium.spaces.MultiDiscrete(np.full((num_envs, self.n), self.single_action_space.n))
        self.state_dim = single.state_space.shape[0]
        self.world: World | None = None
        self._seeds = [EpisodeSeeds() for _ in range(num_envs)]
        self.phase, self.cycle = MOVE, 0
        self.aims = np.full((num_envs, self.n), EMPTY, dtype=np.int64)
        self.tracked = np.zeros((num_envs, self.n, scenario.world.n_targets), dtype=bool)
        self.beacon_pos: np.ndarray | None = None
        self.arrived: np.ndarray | None = None
        self._links: list[np.random.Generator] | None = None
        self._sense_rows()

    @property
    def obs_dim(self) -> int:
        return int(self.single_observation_space.shape[0])

    @property
    def steps(self) -> int:
        """The steps taken in the current episodes: two per cycle."""
        return 2 * self.cycle + (self.phase == ALIGN)

    # -- the API -------------------------------------------------------------------------------------
    def reset(self, seed: int | Sequence[int] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        """Fresh worlds: env b seeded S + b (`seed` S), or seeded seed[b] (a list of num_envs seeds: several envs may
        share a world, as a trainer comparing policies on the same worlds wants), or each env's next seed of its own
        stream (None)."""
        if seed is None or isinstance(seed, (int, np.integer)):
            given = None if seed is None else [int(seed) + b for b in range(self.num_envs)]
        else:
            given = [int(x) for x in seed]
            if len(given) != self.num_envs:
                raise PrlError(f"reset(seed=[...]): {len(given)} seeds for {self.num_envs} envs")
        if given is not None:
            self.action_space.seed(given[0])
        seeds = [s.next(None if given is None else given[b]) for b, s in enumerate(self._seeds)]
        self._begin(seeds)
        return self._flat.reshape(self.num_envs, self.n, -1), self._infos(np.zeros(self.num_envs, dtype=bool),
                                                                           np.zeros((self.num_envs, self.n), bool))

    def step(self, actions: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        if self.world is None:
            raise PrlError("step() before reset()")
        chosen = np.asarray(actions)
        if chosen.shape != (self.num_envs, self.n) or not np.issubdtype(chosen.dtype, np.integer):
            raise PrlError(f"actions: expected integers of shape ({self.num_envs}, {self.n}), got {chosen.dtype} "
                           f"{chosen.shape}")
        masks = self._masks.reshape(self.num_envs, self.n, -1)
        inside = (chosen >= 0) & (chosen < masks.shape[2])
        valid = inside & (np.take_along_axis(masks, np.where(inside, chosen, 0)[..., None], axis=2)[..., 0] == 1)
        invalid = ~valid
        if self.strict and invalid.any():
            b, row = (int(x) for x in np.argwhere(invalid)[0])
            raise InvalidActionError(f"env {b}, uav_{row + 1}: action {int(chosen[b, row])} is not valid in the "
                                     f"{self.phase} phase (valid: {np.flatnonzero(masks[b, row]).tolist()})")
        rewards = np.zeros((self.num_envs, self.n))
        truncated = self.steps + 1 >= self.max_cycles
        rerandomized = np.zeros(self.num_envs, dtype=bool)
        world = self.world
        if self.phase == MOVE:
            goals = candidate_points(world.state.uav_pos, self.scenario.model.move_step,
                                     self.scenario.world.arena_side, N_MOVES)
            pick = np.where(valid, chosen, 0)
            destinations = np.where(valid[..., None],
                                    np.take_along_axis(goals, pick[..., None, None].repeat(2, axis=-1), axis=2)[:, :, 0],
                                    world.state.uav_pos)
            world.move(destinations, valid)
            self.phase = ALIGN
        else:
            ids = self._require_sensed().target_ids.reshape(self.num_envs, self.n, -1)
            slot = chosen - N_MOVES
            aiming = valid & (chosen != aim_nothing(self.k_slots)) & (slot >= 0)
            picked = np.take_along_axis(ids, np.clip(slot, 0, ids.shape[2] - 1)[..., None], axis=2)[..., 0]
            self.aims = np.where(aiming, picked, EMPTY)
            self.tracked, rewards = ground_truth(world, self.scenario, self.aims)
            self.beacon_pos = world.state.uav_pos.copy()
            self.arrived = None if self._links is None else beacons_arrived(self.scenario, self._links, self.n)
            self.cycle += 1
            if not truncated:
                rerandomized[:] = world.begin_cycle()
            self.phase = MOVE
        self._sense()
        observations = self._flat.reshape(self.num_envs, self.n, -1)
        infos = self._infos(rerandomized, invalid)
        terminations = np.zeros((self.num_envs, self.n), dtype=bool)
        truncations = np.full((self.num_envs, self.n), truncated)
        if truncated:
            infos["final_observation"] = observations.copy()
            infos["final_action_mask"] = infos["action_mask"]
            observations, fresh = self.reset()
            infos = {**infos, **{k: v for k, v in fresh.items() if k != "invalid_action"}}
        return observations, rewards, terminations, truncations, infos

    def state(self) -> np.ndarray:
        """(B, state_dim) float32: every env's global state, as `prl.env`'s `state()`."""
        return global_states(self._require_world(), self.aims, self.phase)

    def announced(self) -> np.ndarray:
        """(B N, K) per sensed target slot of each UAV: how many peers of its env announce that target in their last
        beacons, heard within `link.comm_range`, as `prl.env`'s `announced()` counts them; zeros before the first
        cycle ends."""
        obs = self._require_sensed()
        if self.beacon_pos is None:
            return np.zeros(obs.target_ids.shape, dtype=np.int64)
        counts = announcement_counts(self.scenario, obs.own_pos.reshape(self.num_envs, self.n, 2), self.beacon_pos,
                                     self.arrived, self.tracked)
        return slot_counts(obs.target_ids, counts.reshape(self.num_envs * self.n, -1))

    def decision(self) -> Decision:
        """The coming decision of every UAV of every env (row b N + k - 1 is env b's UAV k)."""
        obs, world = self._require_sensed(), self._require_world()
        candidates = candidate_points(world.state.uav_pos, self.scenario.model.move_step,
                                      self.scenario.world.arena_side, N_MOVES).reshape(-1, N_MOVES, 2)
        return Decision(np.tile(np.arange(1, self.n + 1), self.num_envs), self.phase, self.cycle, self._flat.copy(),
                        self._masks.copy(), obs, candidates, self.announced())

    # -- internals -----------------------------------------------------------------------------------
    def _require_sensed(self) -> Observation:
        if self._sensed is None:
            raise PrlError("the environment is not reset (call reset())")
        return self._sensed

    def _require_world(self) -> World:
        if self.world is None:
            raise PrlError("the environment is not reset (call reset())")
        return self.world

    def _begin(self, seeds: list[int]) -> None:
        role = PLACEMENTS[self.placement]
        self.world = World(self.scenario.world, self.scenario.model.move_step, [make_rng(s, role) for s in seeds])
        self.cycle, self.phase = 0, MOVE
        self.aims[:] = EMPTY
        self.tracked[:] = False
        self.beacon_pos = None
        self._links = beacon_links(self.scenario, seeds, self.placement)
        self.world.begin_cycle()
        self._sense()

    def _sense_rows(self) -> None:
        rows = self.num_envs * self.n
        self._masks = np.zeros((rows, N_MOVES + self.k_slots + 1), dtype=np.int8)
        self._flat = np.zeros((rows, self.obs_dim), dtype=np.float32)
        self._sensed: Observation | None = None

    def _sense(self) -> None:
        sensed = self._sensed = observe(self._require_world(), self.phase)
        self._masks = action_masks(sensed, self.k_slots)
        self._flat = flat_observations(sensed, self.charges, self.k_slots, self.m_slots)

    def _infos(self, rerandomized: np.ndarray, invalid: np.ndarray) -> dict[str, Any]:
        return {"action_mask": self._masks.reshape(self.num_envs, self.n, -1), "invalid_action": invalid,
                "phase": self.phase, "cycle": np.full(self.num_envs, self.cycle), "rerandomized": rerandomized}


def vector_env(scenario: str | Scenario = "paper", num_envs: int = 1, seed: int | None = None,
               overrides: dict[str, Any] | None = None, max_cycles: int | None = None, cycles: int | None = None,
               strict: bool = False) -> UavVectorEnv:
    """`num_envs` worlds of a scenario (name or file, with overrides), reset with `seed` when it is given."""
    if not isinstance(scenario, Scenario):
        scenario = load_scenario(scenario, overrides)
    elif overrides:
        scenario = apply_overrides(scenario, overrides)
    env = UavVectorEnv(scenario, num_envs, max_cycles, cycles, strict)
    if seed is not None:
        env.reset(seed)
    return env
