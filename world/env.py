"""The world seen by a trainer: a PettingZoo `ParallelEnv` over the paper's two-phase cycle (`prl.env`).

One `step` is one phase of a cycle (docs/model.md): first every UAV picks one of the 8 candidate moves, then, at the
new location and with the new sensing, one of its K target slots to align its camera with. The reward, the
paper's common reward of each UAV (the world's ground truth: true M_n), comes on the align step; the move step
gives 0. The world re-places everything every `world.rerandomize_s` inside an episode (`infos[a]["rerandomized"]`);
an episode ends by truncation, for every agent at once, after `max_cycles` steps (PettingZoo's meaning: one unit
per step of every agent, so a paper cycle is 2) or, given instead, after `cycles` paper cycles (default
`run.train_steps` cycles).

Actions: `Discrete(8 + K + 1)`, the 8 moves, the K target slots, then aiming at nothing. Move action i (0..7) flies to the point at angle
2 pi i / 8 from +x (0: +x, 2: +y, 4: -x, 6: -y) on the circle of radius `model.move_step` around the UAV, clamped
into the arena; `candidates()` gives every UAV's 8 destinations. Align action 8 + j aims the camera at the target
in slot j (the j-th sensed target by ascending index); 8 + K aims at nothing, the one valid align action of a UAV
that senses no target. The action mask marks the actions valid in the phase (never none). An
action outside the phase's mask (or none given for a live agent) holds the UAV still (move phase) or aims at nothing (align phase) and sets
`infos[a]["invalid_action"]`; with `strict=True` it raises InvalidActionError instead.

Observation of one UAV (`"observation"`, float32): own x, y; the phase (0 move, 1 align); per target slot
(x - own x, y - own y, value, sensed); per peer slot (x - own x, y - own y, charge, sensed). Slots hold what the
UAV senses in ascending target / peer index, then zeros. `sensed()` gives the same sensing at full precision as
the `Observation` our own agents decide from.
"""

from __future__ import annotations

from typing import Any

import gymnasium
import numpy as np
from pettingzoo import ParallelEnv

from common.config import Scenario, apply_overrides, load_scenario
from common.decision import Decision, action_masks, aim_nothing, flat_observations
from common.errors import PrlError
from common.geometry import N_MOVES, candidate_points
from common.observation import ALIGN, EMPTY, MOVE, Observation, slot_counts
from common.rng import make_rng
from world.beacon_link import announcement_counts, beacon_links, beacons_arrived
from world.dynamics import World
from world.sensors import ground_truth, observe

PLACEMENTS = {"train": "world", "test": "test-world"}
"""reset(options={"placement": ...}): the training worlds' placements (default) or the greedy tests' of Table 1."""


class InvalidActionError(PrlError):
    """strict=True: an action outside the phase's mask."""


class EpisodeSeeds:
    """One env's episode seeds, as Gymnasium's envs take them: a seed given is the episode's and starts the env's
    stream; no seed takes the stream's next (started by fresh entropy before any seed was given)."""

    def __init__(self) -> None:
        self._stream: np.random.Generator | None = None

    def next(self, seed: int | None) -> int:
        if seed is not None:
            self._stream = np.random.default_rng(seed)
            return seed
        if self._stream is None:
            self._stream = np.random.default_rng()
        return int(self._stream.integers(2**63 - 1))


def global_states(world: World, aims: np.ndarray, phase: str) -> np.ndarray:
    """(B, state_dim) float32, every run's global state: each UAV's x, y and aim (-1: none), each target's x, y and
    value, the phase (0 move, 1 align)."""
    s, b = world.state, world.batch
    uavs = np.concatenate([s.uav_pos, aims[..., None].astype(float)], axis=2).reshape(b, -1)
    values = np.broadcast_to(world.target_values[None, :, None], (b, len(world.target_values), 1))
    targets = np.concatenate([s.target_pos, values], axis=2).reshape(b, -1)
    return np.concatenate([uavs, targets, np.full((b, 1), float(phase == ALIGN))], axis=1).astype(np.float32)


def agent_name(k: int) -> str:
    """The PettingZoo agent of UAV k (ids as people count them, from 1)."""
    return f"uav_{k}"


class UavParallelEnv(ParallelEnv):
    """N UAVs of one scenario's world; see the module docstring for spaces, rewards and episodes."""

    metadata: dict[str, Any] = {"name": "prl_uav_v0", "render_modes": ["rgb_array"], "is_parallelizable": True, "render_fps": 4}

    def __init__(self, scenario: Scenario, max_cycles: int | None = None, render_mode: str | None = None,
                 strict: bool = False, cycles: int | None = None, flat: bool = False):
        if render_mode not in (None, *self.metadata["render_modes"]):
            raise PrlError(f"render_mode {render_mode!r}: expected one of {self.metadata['render_modes']} or None")
        w = scenario.world
        self.scenario, self.render_mode, self.strict, self.flat = scenario, render_mode, strict, flat
        if max_cycles is not None and cycles is not None:
            raise PrlError(f"max_cycles {max_cycles} and cycles {cycles}: give one (steps, or paper cycles of 2 steps)")
        self.max_cycles = int(max_cycles) if max_cycles is not None else 2 * int(
            scenario.run.train_steps if cycles is None else cycles)
        if self.max_cycles < 1:
            raise PrlError(f"max_cycles {self.max_cycles}: must be at least 1 step")
        self.n, self.k_slots, self.m_slots = w.n_uavs, w.n_targets, w.n_uavs - 1
        self.possible_agents = [agent_name(k) for k in range(1, self.n + 1)]
        self.agents: list[str] = []
        self.charges = np.asarray(w.charges, dtype=float)
        observation = gymnasium.spaces.Box(*self._observation_bounds(), dtype=np.float32)
        self._obs_space = gymnasium.spaces.Dict({
            "observation": observation,
            "action_mask": gymnasium.spaces.Box(0, 1, (N_MOVES + self.k_slots + 1,), dtype=np.int8)})
        self._flat_space = observation
        self._act_space = gymnasium.spaces.Discrete(N_MOVES + self.k_slots + 1)
        self._state_space = gymnasium.spaces.Box(*self._state_bounds(), dtype=np.float32)
        self.world: World | None = None
        self._seeds = EpisodeSeeds()
        self.phase, self.cycle = MOVE, 0
        self.aims = np.full(self.n, EMPTY, dtype=np.int64)
        self.tracked = np.zeros((self.n, self.k_slots), dtype=bool)
        self.beacon_pos: np.ndarray | None = None     # (N, 2) where each UAV was at the last align (its beacon's)
        self.arrived: np.ndarray | None = None        # (1, N, N) which of those beacons reached whom (link losses)
        self._links: list[np.random.Generator] | None = None
        self._sensed: Observation | None = None
        self._masks = np.zeros((self.n, N_MOVES + self.k_slots + 1), dtype=np.int8)
        self._flat = np.zeros((self.n, observation.shape[0]), dtype=np.float32)

    # -- spaces --------------------------------------------------------------------------------------
    def observation_space(self, agent: str) -> gymnasium.spaces.Space:
        """The same object on every call, as PettingZoo asks (every agent has the same space): the Dict of the
        observation and its action mask, or with `flat` the observation's Box alone."""
        return self._flat_space if self.flat else self._obs_space

    @property
    def flat_observation_space(self) -> gymnasium.spaces.Box:
        """One UAV's observation vector (the Dict's "observation"; the whole observation with `flat`)."""
        return self._flat_space

    def action_space(self, agent: str) -> gymnasium.spaces.Discrete:
        return self._act_space

    @property
    def state_space(self) -> gymnasium.spaces.Box:
        return self._state_space

    def _observation_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        side, values = self.scenario.world.arena_side, self.scenario.world.target_values
        low = [0.0, 0.0, 0.0] + [-side, -side, 0.0, 0.0] * self.k_slots
        high = [side, side, 1.0] + [side, side, max(values, default=0.0), 1.0] * self.k_slots
        low += [-side, -side, min(0.0, *self.charges), 0.0] * self.m_slots
        high += [side, side, max(0.0, *self.charges), 1.0] * self.m_slots
        return np.array(low, dtype=np.float32), np.array(high, dtype=np.float32)

    def _state_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """The global state: every UAV's x, y and aim (-1: none), every target's x, y and value, the phase."""
        side, n, t = self.scenario.world.arena_side, self.n, self.k_slots
        values = self.scenario.world.target_values
        low = [0.0, 0.0, -1.0] * n + [0.0, 0.0, 0.0] * t + [0.0]
        high = [side, side, t - 1.0] * n + [side, side, max(values, default=0.0)] * t + [1.0]
        return np.array(low, dtype=np.float32), np.array(high, dtype=np.float32)

    # -- the API -------------------------------------------------------------------------------------
    def reset(self, seed: int | None = None, options: dict | None = None) -> tuple[dict, dict]:
        """A fresh world seeded like `prl train --seed S` with S = `seed` (the action spaces are seeded with it too,
        so a seeded reset repeats exactly, sampled actions included). Without a seed, as Gymnasium's envs: the next
        seed of the env's own stream, which the last seed given started (fresh entropy before any), so every new
        episode differs. Options {"placement": "test"} gives Table 1's greedy-test placements instead."""
        placement = (options or {}).get("placement", "train")
        if placement not in PLACEMENTS:
            raise PrlError(f"reset option placement={placement!r}: expected one of {sorted(PLACEMENTS)}")
        if seed is not None:
            self._act_space.seed(int(seed))
        seed = self._seeds.next(None if seed is None else int(seed))
        w = self.scenario.world
        self.world = World(w, self.scenario.model.move_step, [make_rng(seed, PLACEMENTS[placement])])
        self.agents = list(self.possible_agents)
        self.cycle, self.phase = 0, MOVE
        self.aims[:] = EMPTY
        self.tracked[:] = False
        self.beacon_pos = None
        self._links = beacon_links(self.scenario, [seed], placement)
        self.world.begin_cycle()
        self._sense()
        return self._observations(), self._infos(rerandomized=False, invalid=set())

    def step(self, actions: dict[str, Any]) -> tuple[dict, dict, dict, dict, dict]:
        if not self.agents:
            raise PrlError("step() after the episode ended: call reset()")
        chosen = {k: self._action_of(actions, k) for k in range(1, self.n + 1)}
        invalid = {k for k, a in chosen.items() if not self._valid(k, a)}
        if self.strict and invalid:
            k = min(invalid)
            raise InvalidActionError(f"{agent_name(k)}: action {chosen[k]} is not valid in the {self.phase} phase "
                                     f"(valid: {np.flatnonzero(self._mask(k - 1)).tolist()})")
        rewards = dict.fromkeys(self.agents, 0.0)
        rerandomized = False
        truncated = self.steps + 1 >= self.max_cycles
        if self.phase == MOVE:
            self._move(chosen, invalid)
            self.phase = ALIGN
        else:
            for agent, r in zip(self.possible_agents, self._align(chosen, invalid)):
                rewards[agent] = float(r)
            self.cycle += 1
            if not truncated:
                rerandomized = self._require_world().begin_cycle()
            self.phase = MOVE
        self._sense()
        observations, infos = self._observations(), self._infos(rerandomized, invalid)
        terminations = dict.fromkeys(self.agents, False)
        truncations = dict.fromkeys(self.agents, truncated)
        if truncated:
            self.agents = []
        return observations, rewards, terminations, truncations, infos

    def state(self) -> np.ndarray:
        return global_states(self._require_world(), self.aims[None], self.phase)[0]

    def render(self) -> np.ndarray | None:
        """The Figure 2 picture of the current state as an (H, W, 3) uint8 array (render_mode "rgb_array")."""
        if self.render_mode is None:
            gymnasium.logger.warn("render() without a render_mode: pass render_mode='rgb_array'")
            return None
        from world.render import arena_image  # matplotlib only when rendering
        w = self._require_world()
        s = w.state
        return arena_image(self.scenario, s.uav_pos[0], s.target_pos[0], w.target_values, self.aims,
                           self.tracked_by_target(), f"cycle {self.cycle} ({self.phase} phase next)")

    def close(self) -> None:
        self.world = None

    # -- what policies may read ----------------------------------------------------------------------
    def sensed(self) -> Observation:
        """What every UAV senses for the coming decision, at full precision: row k - 1 is UAV k's own sensing
        (exactly what the world's sensor message carries to its agent)."""
        if self._sensed is None:
            raise PrlError("sensed() before reset()")
        return self._sensed

    def arena(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The whole world (for centralised baselines only): UAV positions (N, 2), target positions (T, 2) and
        values (T,)."""
        w = self._require_world()
        return w.state.uav_pos[0].copy(), w.state.target_pos[0].copy(), w.target_values.copy()

    def tracked_by_target(self) -> np.ndarray:
        """(N, T) which targets each camera held at the end of the last cycle (the ground truth)."""
        return self.tracked.copy()

    @property
    def steps(self) -> int:
        """The steps taken in this episode: two per cycle."""
        return 2 * self.cycle + (self.phase == ALIGN)

    def announced(self) -> np.ndarray:
        """(N, K) per sensed target slot of each UAV: how many peers announce that target in their last beacons
        (the tracked sets and positions of the last cycle's align, heard within `link.comm_range` and not lost to
        `link.loss` or `link.beacon_loss`, drawn as the in-process runner draws them), as an agent node counts them
        from the beacons it heard; zeros before the first cycle ends."""
        obs = self.sensed()
        if self.beacon_pos is None:
            return np.zeros(obs.target_ids.shape, dtype=np.int64)
        counts = announcement_counts(self.scenario, obs.own_pos[None], self.beacon_pos[None], self.arrived,
                                     self.tracked[None])
        return slot_counts(obs.target_ids, counts[0])

    def decision(self) -> Decision:
        """The coming decision of every UAV (row k - 1 is UAV k), as the policy interface gives it."""
        obs = self.sensed()
        return Decision(np.arange(1, self.n + 1), self.phase, self.cycle,
                        self._flat.copy(), self._masks.copy(), obs,
                        self.candidates(), self.announced())

    def candidates(self) -> np.ndarray:
        """(N, 8, 2) the destinations of the 8 move actions of every UAV."""
        s, m = self._require_world(), self.scenario.model
        return candidate_points(s.state.uav_pos[0], m.move_step, self.scenario.world.arena_side, N_MOVES)

    # -- internals -----------------------------------------------------------------------------------
    def _require_world(self) -> World:
        if self.world is None:
            raise PrlError("the environment is not reset (call reset())")
        return self.world

    def _action_of(self, actions: dict[str, Any], k: int) -> int | None:
        action = actions.get(agent_name(k))
        if action is None:
            return None
        try:
            return int(action)
        except (TypeError, ValueError):
            raise PrlError(f"{agent_name(k)}: action {action!r} is not an integer") from None

    def _valid(self, k: int, action: int | None) -> bool:
        return action is not None and 0 <= action <= aim_nothing(self.k_slots) and bool(self._mask(k - 1)[action])

    def _move(self, chosen: dict[int, int | None], invalid: set[int]) -> None:
        w = self._require_world()
        pos = w.state.uav_pos[0]
        goals, active = self.candidates(), np.ones(self.n, dtype=bool)
        destinations = pos.copy()
        for k, a in chosen.items():
            if k in invalid:
                active[k - 1] = False
            else:
                destinations[k - 1] = goals[k - 1, a]
        w.move(destinations[None], active[None])

    def _align(self, chosen: dict[int, int | None], invalid: set[int]) -> np.ndarray:
        w, ids = self._require_world(), self.sensed().target_ids
        nothing = aim_nothing(self.k_slots)
        self.aims[:] = [EMPTY if k in invalid or a is None or a == nothing else ids[k - 1, a - N_MOVES]
                        for k, a in chosen.items()]
        tracked, rewards = ground_truth(w, self.scenario, self.aims[None])
        self.tracked = tracked[0]
        self.beacon_pos = w.state.uav_pos[0].copy()
        self.arrived = None if self._links is None else beacons_arrived(self.scenario, self._links, self.n)
        return rewards[0]

    def _sense(self) -> None:
        self._sensed = observe(self._require_world(), self.phase)
        self._masks = action_masks(self._sensed, self.k_slots)
        self._flat = flat_observations(self._sensed, self.charges, self.k_slots, self.m_slots)

    def _mask(self, row: int) -> np.ndarray:
        return self._masks[row]

    def _observations(self) -> dict[str, Any]:
        if self.flat:
            return {agent: self._flat[i] for i, agent in enumerate(self.possible_agents) if agent in self.agents}
        return {agent: {"observation": self._flat[i], "action_mask": self._masks[i]}
                for i, agent in enumerate(self.possible_agents) if agent in self.agents}

    def _infos(self, rerandomized: bool, invalid: set[int]) -> dict[str, dict[str, Any]]:
        infos: dict[str, dict[str, Any]] = {
            agent_name(k): {"phase": self.phase, "cycle": self.cycle, "rerandomized": rerandomized,
                            "invalid_action": k in invalid}
            for k in range(1, self.n + 1) if agent_name(k) in self.agents}
        if self.flat:                     # the mask, which the Dict observation carries, rides in the infos
            for i, agent in enumerate(self.possible_agents):
                if agent in infos:
                    infos[agent]["action_mask"] = self._masks[i]
        return infos


def parallel_env(scenario: str | Scenario = "paper", overrides: dict[str, Any] | None = None,
                 max_cycles: int | None = None, render_mode: str | None = None, strict: bool = False,
                 cycles: int | None = None, flat: bool = False) -> UavParallelEnv:
    """The environment of a built-in scenario name or scenario file, with `section.field` overrides as `--set`
    gives them (a broken scenario or override raises ScenarioError naming it). An episode is `max_cycles` steps
    (PettingZoo's meaning) or `cycles` paper cycles (2 steps each); default `run.train_steps` cycles."""
    if not isinstance(scenario, Scenario):
        scenario = load_scenario(scenario, overrides)
    elif overrides:
        scenario = apply_overrides(scenario, overrides)
    return UavParallelEnv(scenario, max_cycles, render_mode, strict, cycles, flat)
