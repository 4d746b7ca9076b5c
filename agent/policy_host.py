"""An agent host whose UAVs fly a policy of the policy interface (common/decision.py: random, greedy or an outside
class) instead of the fuzzy learner. The loop, the clocks, the keys, the beacons and the stats are the host's own;
what differs is each step of a cycle:

- a decision is the hosted UAVs' sensing turned into exactly what `prl.env` gives a policy (the observation
  vector, the action mask, the move destinations, the peers' announcements of the previous cycle), decided for the
  UAVs ready together in one call;
- an action outside the mask, or a policy that raises, holds the UAV still (move) or aims at nothing (align), as in
  the env, and counts in its `policy_errors` (NodeStats); the mission goes on;
- the reward is the paper's common reward from the UAV's own tracked set and its peers' beacons (what the fuzzy
  learner receives), given to the policy's `learn` hook. No Learning messages: they carry the fuzzy rule bases.

Checkpoints are not written: a policy's state comes from `--policy-state` (its `load`), and a restarted process
starts from it again.
"""

from __future__ import annotations

import logging
import threading

import numpy as np

from agent.clocks import Batch
from agent.node import AgentHost, observations
from agent.policy import PolicyLabels
from common import keys
from common.bus import put_all
from common.config import Scenario
from common.decision import Decision, Policy, action_masks, flat_observations
from common.geometry import N_MOVES, candidate_points, distances, fov_sets, reward
from common.messages import Beacon, Command, Sensors
from common.observation import ALIGN, EMPTY, MOVE, Observation, slot_counts
from common.transport import Transport

ERROR_LOG_EVERY = 100          # a failing policy is logged on its first failure and every this many after


class PolicyHost(AgentHost):
    def __init__(self, scenario: Scenario, transport: Transport, uavs: list[int], labels: PolicyLabels,
                 policy: Policy, stop: threading.Event, log: logging.Logger, decision_delay_s: float = 0.0,
                 run: str = ""):
        super().__init__(scenario, transport, uavs, labels, dict.fromkeys(uavs), {}, stop, log, decision_delay_s, run)
        self.policy = policy
        self.charges = np.asarray(scenario.world.charges, dtype=float)
        self.mode_since = np.zeros(len(uavs), dtype=np.int64)     # per row: the cycle its current mode began
        self.held: dict[int, tuple[np.ndarray, ...]] = {}         # per row: its align's (ids, tracked, distances, values)
        self._failures = 0
        self._hook("reset", list(uavs), scenario.run.seed, "train")

    def _hook(self, name: str, *args: object) -> None:
        fn = getattr(self.policy, name, None)
        if callable(fn):
            try:
                fn(*args)
            except Exception as exc:     # an outside policy's failure must not stop the mission
                self._failed(f"{name}()", exc)

    def _failed(self, what: str, exc: BaseException) -> None:
        self._failures += 1
        if self._failures % ERROR_LOG_EVERY == 1:
            self.log.warning("policy %s failed (%s: %s); failure %d", what, type(exc).__name__, exc, self._failures)

    # -- modes: no fuzzy state to carry ---------------------------------------------------------------
    def sense(self, i: int, msg: Sensors) -> None:
        if msg.mode != self.uavs[i].mode:
            self.mode_since[i] = msg.step
        super().sense(i, msg)

    def _enter_mode(self, i: int, mode: str, save: bool = True) -> None:
        h = self.uavs[i]
        if mode == h.mode:
            return
        h.mode = mode
        self._hook("reset", [h.k], self.scenario.run.seed, mode)
        self.log.info("UAV %d: %s phase", h.k, mode)

    def save(self, i: int) -> None:
        """Nothing to checkpoint (see the module docstring)."""

    # -- a cycle's steps ------------------------------------------------------------------------------
    def _decision(self, batch: Batch, phase: str) -> tuple[Decision, np.ndarray]:
        rows = np.array([i for i, _ in batch])
        ids = np.array([self.uavs[i].k for i in rows])
        obs = observations([m for _, m in batch], phase, ids.tolist())
        s, w = self.scenario, self.scenario.world
        step = batch[0][1].step
        counts = self.book.announced_in(rows, ids, step - 1, obs.own_pos, s.link.comm_range, w.n_targets)
        counts[step - 1 < self.mode_since[rows]] = 0          # the last cycle was another world
        per_slot = slot_counts(obs.target_ids, counts)
        decision = Decision(ids, phase, step, flat_observations(obs, self.charges, w.n_targets, w.n_uavs - 1),
                            action_masks(obs, w.n_targets),
                            obs, candidate_points(obs.own_pos, s.model.move_step, w.arena_side, N_MOVES), per_slot)
        return decision, rows

    def _actions(self, decision: Decision, rows: np.ndarray) -> np.ndarray:
        """The policy's actions, -1 where it chose outside the mask or failed (counted per UAV)."""
        try:
            actions = np.asarray(self.policy.act(decision)).astype(np.int64).reshape(len(rows))
        except Exception as exc:           # an outside policy's failure is counted, never fatal
            self._failed("act()", exc)
            actions = np.full(len(rows), -1)
        width = decision.action_mask.shape[1]
        inside = (actions >= 0) & (actions < width)
        valid = inside & (decision.action_mask[np.arange(len(rows)), np.where(inside, actions, 0)] == 1)
        self.policy_errors[rows[~valid]] += 1
        return np.where(valid, actions, -1)

    def decide_move(self, batch: Batch) -> None:
        decision, rows = self._decision(batch, MOVE)
        actions = self._actions(decision, rows)
        commands = []
        for b, (i, m) in enumerate(batch):
            h = self.uavs[i]
            a = int(actions[b])
            destination = decision.candidates[b, a].tolist() if a >= 0 else m.own_pos
            commands.append(h.node.prepare(keys.cmd(self.run_id, h.k), Command, m.step, m.sim_time,
                                           {"phase": MOVE, "destination": destination, "aim": -1}))
            h.moved_at = h.last_step = m.step
        put_all(commands)

    def decide_align(self, batch: Batch) -> None:
        decision, rows = self._decision(batch, ALIGN)
        actions = self._actions(decision, rows)
        obs: Observation = decision.sensed
        w = self.scenario.world
        views = fov_sets(obs.own_pos, obs.target_pos, obs.target_pos, w.half_fov_rad, w.camera_range)
        views &= obs.target_seen[:, None, :]
        target_dist = distances(obs.own_pos, obs.target_pos)
        messages = []
        for b, (i, m) in enumerate(batch):
            h, pos = self.uavs[i], m.own_pos
            slot = int(actions[b]) - N_MOVES
            aim = int(obs.target_ids[b, slot]) if slot >= 0 else EMPTY
            tracked = views[b, slot] if slot >= 0 else np.zeros(obs.target_ids.shape[1], dtype=bool)
            self.held[i] = (obs.target_ids[b], tracked, target_dist[b], obs.target_values[b])
            messages.append(h.node.prepare(keys.cmd(self.run_id, h.k), Command, m.step, m.sim_time,
                                           {"phase": ALIGN, "destination": pos, "aim": aim}))
            messages.append(h.node.prepare(keys.beacon(self.run_id, h.k), Beacon, m.step, m.sim_time,
                                           {"pos": pos, "aim": aim, "tracked": obs.target_ids[b, tracked].tolist()}))
            h.last_step = m.step
        put_all(messages)

    def finish_cycle(self, batch: Batch, counted: np.ndarray) -> None:
        """Each UAV's reward from its tracked set and the beacons of the peers `counted` (as the fuzzy learner's),
        then the policy's `learn` hook."""
        rows = np.array([i for i, _ in batch])
        own_pos = np.array([m.own_pos for _, m in batch])
        s, m_ = self.scenario, self.scenario.model
        held = [self.held.pop(i, None) for i, _ in batch]      # None: no align of this cycle here (nothing tracked)
        slots = np.full((len(batch), max((len(h[0]) for h in held if h is not None), default=1)), EMPTY)
        for b, h in enumerate(held):
            if h is not None:
                slots[b, :len(h[0])] = h[0]
        announced = self.book.announced(rows, counted, own_pos, s.link.comm_range, slots)
        rewards = np.zeros(len(batch))
        for b, (i, msg) in enumerate(batch):
            if held[b] is not None:
                target_ids, tracked, dist, values = held[b]
                peers = announced[b, :len(target_ids)]
                rewards[b] = reward(tracked, dist, values, tracked.astype(np.int64) + peers, m_.d_floor,
                                    m_.reward_exponent)
            h = self.uavs[i]
            h.cycles += h.mode == "train"
            h.next_step = msg.step + 1
            h.reward = float(rewards[b])
        self._hook("learn", [self.uavs[i].k for i in rows], rewards)

