"""The brain of hosted UAVs that fly a policy of the policy interface (common/decision.py: random, greedy or an
outside class) instead of the fuzzy learner. The loop, the clocks, the keys, the beacons and the stats are the
host's own; the brain makes each step of a cycle:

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

import numpy as np

from agent.brain import Batch, BrainHost, observations
from common.decision import Decision, Policy, action_masks, aim_nothing, flat_observations
from common.geometry import N_MOVES, candidate_points, distances, fov_sets, reward
from common.messages import BeaconBundle, CommandBundle
from common.node import put_all
from common.observation import ALIGN, EMPTY, MOVE, Observation, slot_counts

ERROR_LOG_EVERY = 100          # a failing policy is logged on its first failure and every this many after


class PolicyBrain:
    """Any Policy flying every hosted UAV, the UAVs ready together decided in one call."""

    def __init__(self, host: BrainHost, policy: Policy):
        self.host, self.policy = host, policy
        s = host.scenario
        n_rows = len(host.uavs)
        self.charges = np.asarray(s.world.charges, dtype=float)
        self.mode_since = np.zeros(n_rows, dtype=np.int64)      # per row: the cycle its current mode began
        self.held: dict[int, tuple[np.ndarray, ...]] = {}       # per row: its align's (ids, tracked, distances, values)
        self._failures = 0
        self._hook("reset", [h.k for h in host.uavs], s.run.seed, "train")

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
            self.host.log.warning("policy %s failed (%s: %s); failure %d", what, type(exc).__name__, exc, self._failures)

    # -- modes: no fuzzy state to carry ---------------------------------------------------------------
    def enter_mode(self, row: int, mode: str, step: int) -> None:
        h = self.host.uavs[row]
        self.mode_since[row] = step
        h.mode = mode
        self._hook("reset", [h.k], self.host.scenario.run.seed, mode)
        self.host.log.info("UAV %d: %s phase", h.k, mode)

    def rewind(self, row: int, step: int) -> None:
        """Nothing to reload: a policy's state is its own (`--policy-state` on a restart)."""

    def save(self, row: int) -> None:
        """Nothing to checkpoint (see the module docstring)."""

    # -- a cycle's steps ------------------------------------------------------------------------------
    def _decision(self, batch: Batch, phase: str) -> tuple[Decision, np.ndarray]:
        rows = np.array([i for i, _ in batch])
        ids = np.array([self.host.uavs[i].k for i in rows])
        obs = observations([m for _, m in batch], phase, ids.tolist())
        s, w = self.host.scenario, self.host.scenario.world
        step = batch[0][1].step
        counts = self.host.book.announced_in(rows, ids, step - 1, obs.own_pos, s.link.comm_range, w.n_targets)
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
        self.host.policy_errors[rows[~valid]] += 1
        return np.where(valid, actions, -1)

    def decide_move(self, batch: Batch) -> None:
        decision, rows = self._decision(batch, MOVE)
        actions = self._actions(decision, rows)
        commands = []
        for b, (i, m) in enumerate(batch):
            h = self.host.uavs[i]
            a = int(actions[b])
            destination = decision.candidates[b, a].tolist() if a >= 0 else m.own_pos
            commands.append((i, m, (MOVE, destination, -1)))
            h.moved_at = h.last_step = m.step
        put_all(self.host.bundles(CommandBundle, commands))

    def decide_align(self, batch: Batch) -> None:
        decision, rows = self._decision(batch, ALIGN)
        actions = self._actions(decision, rows)
        obs: Observation = decision.sensed
        w = self.host.scenario.world
        views = fov_sets(obs.own_pos, obs.target_pos, obs.target_pos, w.half_fov_rad, w.camera_range)
        views &= obs.target_seen[:, None, :]
        target_dist = distances(obs.own_pos, obs.target_pos)
        nothing = aim_nothing(w.n_targets)
        commands, beacons = [], []
        for b, (i, m) in enumerate(batch):
            h, pos = self.host.uavs[i], m.own_pos
            slot = int(actions[b]) - N_MOVES if N_MOVES <= actions[b] < nothing else -1     # -1: aim at nothing
            aim = int(obs.target_ids[b, slot]) if slot >= 0 else EMPTY
            tracked = views[b, slot] if slot >= 0 else np.zeros(obs.target_ids.shape[1], dtype=bool)
            self.held[i] = (obs.target_ids[b], tracked, target_dist[b], obs.target_values[b])
            commands.append((i, m, (ALIGN, pos, aim)))
            beacons.append((i, m, (pos, aim, obs.target_ids[b, tracked].tolist())))
            h.last_step = m.step
        put_all(self.host.bundles(CommandBundle, commands) + self.host.bundles(BeaconBundle, beacons))

    def finish_cycle(self, batch: Batch, counted: np.ndarray) -> None:
        """Each UAV's reward from its tracked set and the beacons of the peers `counted` (as the fuzzy learner's),
        then the policy's `learn` hook."""
        rows = np.array([i for i, _ in batch])
        own_pos = np.array([m.own_pos for _, m in batch])
        s, m_ = self.host.scenario, self.host.scenario.model
        held = [self.held.pop(i, None) for i, _ in batch]      # None: no align of this cycle here (nothing tracked)
        slots = np.full((len(batch), max((len(h[0]) for h in held if h is not None), default=1)), EMPTY)
        for b, kept in enumerate(held):
            if kept is not None:
                slots[b, :len(kept[0])] = kept[0]
        announced = self.host.book.announced(rows, counted, own_pos, s.link.comm_range, slots)
        rewards = np.zeros(len(batch))
        for b, ((i, msg), kept) in enumerate(zip(batch, held)):
            if kept is not None:
                target_ids, tracked, dist, values = kept
                peers = announced[b, :len(target_ids)]
                rewards[b] = reward(tracked, dist, values, tracked.astype(np.int64) + peers, m_.d_floor,
                                    m_.reward_exponent)
            h = self.host.uavs[i]
            h.cycles += h.mode == "train"
            h.next_step = msg.step + 1
            h.reward = float(rewards[b])
        self._hook("learn", [self.host.uavs[i].k for i in rows], rewards)

