"""The paper's brain: the hosted UAVs' fuzzy policy pairs (rows of one PolicyPair) and their checkpoints.

The UAVs ready together decide as rows of one `PolicyPair`, so the per-decision Python cost is paid once per batch;
the model is the same code at any batch size and gives the same bits. Each UAV's rule bases, exploration,
generator and pending decisions are saved every `run.checkpoint_every` cycles and on exit, and restored on resume
or when the world goes back to a cycle it has a checkpoint of.
"""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np

from agent.brain import Batch, BrainHost, observations
from agent.checkpoint import Checkpoint, load_checkpoint, previous_path, save_checkpoint
from agent.fuzzy_pair import PolicyLabels, PolicyPair
from common.errors import DISK_FULL
from common.messages import BeaconBundle, CommandBundle, LearningBundle
from common.node import put_all
from common.observation import ALIGN, MOVE
from common.rng import make_rng


class FuzzyBrain:
    """The fuzzy learner of every hosted UAV, one row each."""

    def __init__(self, host: BrainHost, labels: PolicyLabels, resumes: dict[int, Checkpoint]):
        self.host, self.labels = host, labels
        s = host.scenario
        ks = [h.k for h in host.uavs]
        self.pair = PolicyPair(s, labels, np.full(len(ks), s.learning.td_lambda), [make_rng(s.run.seed, "agent", k)
                                                                                    for k in ks])
        self.all_rows = np.arange(len(ks))
        self.train_epsilon = np.full(len(ks), s.learning.epsilon_start)   # per row: ε to report in the test phase
        row_of = {k: i for i, k in enumerate(ks)}
        for k, ckpt in resumes.items():
            self._restore(row_of[k], ckpt)
            host.log.info("UAV %d resumed from %s at cycle %d in %s (epsilon %.4f)", k, host.uavs[row_of[k]].checkpoint,
                          ckpt.step, ckpt.mode, ckpt.epsilon)

    # -- one UAV's state ----------------------------------------------------------------------------
    def _fresh(self, k: int, mode: str) -> PolicyPair:
        """UAV k's policy pair as it starts a phase: learning from zero (train), or greedy with a fresh generator
        and learning off (test, as the in-process test)."""
        s = self.host.scenario
        if mode == "train":
            return PolicyPair(s, self.labels, np.array([s.learning.td_lambda]), [make_rng(s.run.seed, "agent", k)])
        pair = PolicyPair(s, self.labels, np.array([0.0]), [make_rng(s.run.seed, "test-agent", k)])
        pair.learning = False
        pair.epsilon = np.zeros(1)        # greedy: what it acts with is what it reports
        return pair

    def _restore(self, i: int, ckpt: Checkpoint) -> None:
        """Carry on exactly where the checkpoint was saved: rule bases, exploration, generator, pending decisions."""
        h = self.host.uavs[i]
        p = self._fresh(h.k, ckpt.mode)
        p.motion.q, p.sensor.q = np.array([ckpt.q_motion]), np.array([ckpt.q_sensor])
        p.motion.trace, p.sensor.trace = np.array([ckpt.trace_motion]), np.array([ckpt.trace_sensor])
        self.train_epsilon[i] = ckpt.epsilon
        if ckpt.mode == "train":
            p.epsilon = np.array([ckpt.epsilon])
        if ckpt.rng_state is not None:
            p.rngs[0].bit_generator.state = ckpt.rng_state
        p.last_reward = np.array([ckpt.last_reward])
        if len(ckpt.announced) == p.announced.shape[1]:
            p.announced = np.array([ckpt.announced], dtype=np.int64)
        for learner, phi, episode in ((p.motion, ckpt.pending_motion, ckpt.episode_motion),
                                      (p.sensor, ckpt.pending_sensor, ckpt.episode_sensor)):
            if phi:
                learner.remember(np.array([phi]), np.array([episode]))
        h.mode, h.cycles, h.next_step = ckpt.mode, ckpt.step, ckpt.next_step
        self.pair.put(np.array([i]), p)

    def enter_mode(self, row: int, mode: str, step: int) -> None:
        """At the start of the test phase: save, then learning off, greedy, a fresh generator (as the in-process
        test)."""
        h = self.host.uavs[row]
        self.save(row)
        self.train_epsilon[row] = float(self.pair.epsilon[row])
        h.mode = mode
        p = self._fresh(h.k, mode)
        p.motion.q, p.sensor.q = self.pair.motion.q[[row]].copy(), self.pair.sensor.q[[row]].copy()
        self.pair.put(np.array([row]), p)
        self.host.log.info("UAV %d: %s phase%s", h.k, mode, ": learning off, greedy" if mode == "test" else "")

    def rewind(self, row: int, step: int) -> None:
        """Reload this UAV's own checkpoint of cycle `step` if it has one (then the mission goes on exactly as if
        nothing had happened), else go on with what it has learned since. The world may have died before writing
        the checkpoint the agents already wrote, so the one before it is kept too."""
        h = self.host.uavs[row]
        candidates = [h.checkpoint, previous_path(h.checkpoint)] if h.checkpoint else []
        ckpt = next((c for c in (load_checkpoint(p) for p in candidates if p.is_file()) if c.next_step == step), None)
        if ckpt is not None:
            self._restore(row, ckpt)
            self.host.log.warning("UAV %d: the world went back to cycle %d: reloaded my checkpoint of that cycle",
                                  h.k, step)
        else:
            self.host.log.warning("UAV %d: the world went back to cycle %d (I was at %d) and I have no checkpoint of "
                                  "that cycle: going on with what I learned since", h.k, step, h.last_step)

    # -- the three steps of a cycle ---------------------------------------------------------------------
    def _by_mode(self, batch: Batch) -> Iterator[tuple[np.ndarray, PolicyPair, list[int]]]:
        """Per phase (train, test) of the batch: its rows, their policies as one pair (to use, then written back
        when the loop body is done) and their positions in the batch. A batch of every row in order, all in one
        phase (a lone agent's, a lockstep host's), is the pair itself: no copies."""
        uavs = self.host.uavs
        modes = {uavs[i].mode for i, _ in batch}
        if len(modes) == 1 and len(batch) == len(uavs) and all(i == j for j, (i, _) in enumerate(batch)):
            self.pair.learning = modes.pop() == "train"
            yield self.all_rows, self.pair, list(range(len(batch)))
            return
        for mode in ("train", "test"):
            where = [j for j, (i, _) in enumerate(batch) if uavs[i].mode == mode]
            if not where:
                continue
            rows = np.array([batch[j][0] for j in where])
            sub = self.pair.take(rows)
            sub.learning = mode == "train"
            yield rows, sub, where
            self.pair.put(rows, sub)

    def decide_move(self, batch: Batch) -> None:
        uavs = self.host.uavs
        commands = []
        for _, sub, where in self._by_mode(batch):
            chosen = [batch[j] for j in where]
            destinations = sub.decide_move(observations([m for _, m in chosen], MOVE, [uavs[i].k for i, _ in chosen]))
            for (i, m), destination in zip(chosen, destinations.tolist()):
                commands.append((i, m, (MOVE, destination, -1)))
                uavs[i].moved_at = uavs[i].last_step = m.step
        put_all(self.host.bundles(CommandBundle, commands))

    def decide_align(self, batch: Batch) -> None:
        uavs = self.host.uavs
        commands, beacons = [], []
        for _, sub, where in self._by_mode(batch):
            chosen = [batch[j] for j in where]
            aims = sub.decide_align(observations([m for _, m in chosen], ALIGN, [uavs[i].k for i, _ in chosen]))
            for j, ((i, m), aim) in enumerate(zip(chosen, aims.tolist())):
                pos = m.own_pos
                commands.append((i, m, (ALIGN, pos, aim)))
                beacons.append((i, m, (pos, aim, sub.target_ids[j, sub.tracked[j]].tolist())))
                uavs[i].last_step = m.step
        put_all(self.host.bundles(CommandBundle, commands) + self.host.bundles(BeaconBundle, beacons))

    def finish_cycle(self, batch: Batch, counted: np.ndarray) -> None:
        """The reward of each UAV of the batch from the beacons of the peers `counted` that are within radio range
        of this cycle's location, as the in-process runner counts them; then their Learning rows."""
        host = self.host
        uavs, s = host.uavs, host.scenario
        rows = np.array([i for i, _ in batch])
        own_pos = np.array([m.own_pos for _, m in batch])
        learning = []
        every_target = np.arange(s.world.n_targets)
        for _, sub, where in self._by_mode(batch):
            peers = host.book.announced(rows[where], counted[where], own_pos[where], s.link.comm_range, sub.target_ids)
            by_target = None if s.model.sensor_peers != "announced" else host.book.announced(
                rows[where], counted[where], own_pos[where], s.link.comm_range, np.tile(every_target, (len(where), 1)))
            rewards = sub.end_cycle(peers, by_target).tolist()
            learned = zip(rewards, sub.epsilon.tolist(), sub.sensor.q.tolist(), sub.motion.q.tolist(),
                          sub.sensor.last_delta.tolist(), sub.motion.last_delta.tolist())
            for b, values in zip(where, learned):
                i, m = batch[b]
                h = uavs[i]
                learning.append((i, m, (h.mode, *values)))
                h.cycles += h.mode == "train"
                h.next_step = m.step + 1
                h.reward = values[0]
        put_all(host.bundles(LearningBundle, learning))
        every = s.run.checkpoint_every
        for i, m in batch:
            if (m.step + 1) % every == 0:     # at the world's checkpoints' cycles
                self.save(i)

    # -- checkpoints ----------------------------------------------------------------------------------
    def save(self, row: int) -> None:
        """Checkpoint everything UAV row `row`'s next cycle needs (call it between its cycles)."""
        h, p, s = self.host.uavs[row], self.pair, self.host.scenario
        if h.checkpoint is None:
            return
        epsilon = float(p.epsilon[row]) if h.mode == "train" else float(self.train_epsilon[row])
        pending = {f"pending_{name}": tuple(map(float, learner.last_phi[row])) if learner.pending[row] else ()
                   for name, learner in (("motion", p.motion), ("sensor", p.sensor))}
        state = dict(mode=h.mode, next_step=h.next_step, rng_state=p.rngs[row].bit_generator.state,
                     last_reward=float(p.last_reward[row]), announced=tuple(p.announced[row].tolist()),
                     episode_motion=int(p.motion.episode[row]), episode_sensor=int(p.sensor.episode[row]), **pending)
        try:
            save_checkpoint(Checkpoint.of(s, h.k, self.host.run_id, h.cycles, epsilon, p.motion.q[row],
                                          p.sensor.q[row], p.motion.trace[row], p.sensor.trace[row], **state),
                            h.checkpoint, keep_previous=True)
        except OSError as exc:
            if exc.errno not in DISK_FULL:
                raise
            self.host.log.error("UAV %d: cannot save %s (%s); learning goes on, the last saved checkpoint stays",
                                h.k, h.checkpoint, exc.strerror)
