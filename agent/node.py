"""The agent node (`prl agent --uav K`, or an agent host: `--uav 1-100`, `--uav 1,4,7-9`): the brains of one or
many UAVs in one process, on any machine that reaches a router.

For each hosted UAV k:
Publishes:  prl/{run}/uav/{k}/cmd (Command), prl/{run}/uav/{k}/beacon (Beacon),
            prl/{run}/uav/{k}/learning (Learning, every cycle), prl/{run}/stats/agent/{k} (NodeStats)
Subscribes: prl/{run}/uav/{k}/sensors (Sensors)
Liveliness: prl/{run}/alive/agent/{k}
Once per process: subscribes prl/{run}/uav/*/beacon (peers' Beacons, its own UAVs' too: decoded once, then heard by
each hosted UAV through its own link model), prl/{run}/world/status (Status) and liveliness
prl/{run}/alive/agent/*; queries prl/{run}/world/info (the world's scenario fingerprint and resolved TOML).

Before its UAVs declare their tokens it asks the world for its scenario and refuses to join another scenario's
mission (exit 2, naming every differing field). Each hosted UAV is a full agent of its own: its own keys and sender
identity, generator, link model, checkpoint (which must be its own: UAV, run, scenario) and stats. It decides from
its own sensor messages and the beacons that reached it only (its process peers' beacons come back over the bus
like everyone's), computes its own reward, and saves its rule bases every `run.checkpoint_every` cycles and on
exit. What the host adds is batching: the UAVs that are ready at the same moment decide together, as rows of one
PolicyPair, so the per-decision Python cost is paid once per batch; the model is the same code at any batch size
and gives the same bits. One event loop (`AgentHost.run`) reads the inbox; the clock is a strategy
(agent/clocks.py). A peer's beacon is heard if it is within `link.comm_range` of the UAV's location when the
cycle's reward is computed, as in the in-process runner.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from agent.beacons import BeaconBook
from agent.checkpoint import Checkpoint, check_fits, load_checkpoint, previous_path, save_checkpoint
from agent.clocks import CLOCKS, Batch
from agent.labels import load_labels
from agent.policy import PolicyLabels, PolicyPair
from common import keys
from common.bus import Inbox, Node, Received, Source, ZenohTransport, close_all, load_config, open_session, put_all
from common.config import Scenario, check_world_info
from common.decision import Policy
from common.errors import DISK_FULL, CheckpointError, MismatchError, PrlError, WorldLost
from common.keys import uav_spec
from common.messages import Beacon, Command, Learning, Limits, Sensors, Status
from common.observation import ALIGN, MOVE, Observation, sensed, single
from common.rng import make_rng
from common.transport import Transport

STATS_INTERVAL_S = 1.0
WORLD_INFO_TIMEOUT_S = 0.5
FOREIGN_STATUS_CHECK_S = 5.0


def observations(msgs: list[Any], phase: str, ks: list[int]) -> Observation:
    """The Observation (A = len(msgs)) that the sensor messages (checked structs: lists) of UAVs `ks` carry, one row
    each (a listing of a UAV itself is ignored)."""
    peer_ids, peer_pos = [m.uav_ids for m in msgs], [m.uav_pos for m in msgs]
    for j, (m, k) in enumerate(zip(msgs, ks)):
        if k - 1 in m.uav_ids:
            kept = [(i, p) for i, p in zip(m.uav_ids, m.uav_pos) if i != k - 1]
            peer_ids[j], peer_pos[j] = [i for i, _ in kept], [p for _, p in kept]
    if len(msgs) == 1:                 # a lone agent: its lists as they are, without the batch's array calls
        m = msgs[0]
        return single(phase, m.step, m.episode, np.array(m.own_pos), np.array(peer_ids[0], dtype=np.int64),
                      np.array(peer_pos[0], dtype=np.float64).reshape(-1, 2), np.array(m.target_ids, dtype=np.int64),
                      np.array(m.target_pos, dtype=np.float64).reshape(-1, 2),
                      np.array(m.target_values, dtype=np.float64))
    return sensed(phase, msgs[0].step, np.array([m.episode for m in msgs]), np.array([m.own_pos for m in msgs]),
                  peer_ids, peer_pos, [m.target_ids for m in msgs], [m.target_pos for m in msgs],
                  [m.target_values for m in msgs])


@dataclass
class Hosted:
    """One hosted UAV's own part: its node (keys, identity, link model, counters) and where it stands."""

    k: int
    node: Node
    checkpoint: Path | None
    train_epsilon: float
    mode: str = "train"
    cycles: int = 0
    next_step: int = -1                   # the world cycle after the last one it finished
    last_step: int = -1
    moved_at: int | None = None
    reward: float = 0.0
    stats_window: tuple[float, int] = field(default_factory=lambda: (time.monotonic(), 0))


class AgentHost:
    """The policy pairs of the hosted UAVs (rows of one PolicyPair), driven by messages."""

    def __init__(self, scenario: Scenario, transport: Transport, uavs: list[int], labels: PolicyLabels,
                 checkpoints: dict[int, Path | None], resumes: dict[int, Checkpoint], stop: threading.Event,
                 log: logging.Logger, decision_delay_s: float = 0.0, run: str = ""):
        self.scenario, self.stop, self.log, self.labels = scenario, stop, log, labels
        self.decision_delay_s = decision_delay_s
        self.n = n = scenario.world.n_uavs
        self.transport = transport
        limits, seed = Limits.of(scenario), scenario.run.seed
        inbox = Inbox()
        self.shared = Node(transport, run, "host", f"{uavs[0]}-{uavs[-1]}", limits, inbox=inbox,
                           owns_transport=False)
        self.run_id = self.shared.run
        self.uavs = [Hosted(k, Node(transport, run, "agent", k, limits, scenario.link, make_rng(seed, "link", k),
                                    inbox=inbox, owns_transport=False),
                            checkpoints.get(k), scenario.learning.epsilon_start) for k in uavs]
        self.row_of = {k: i for i, k in enumerate(uavs)}
        self.row_of_sensors = {keys.sensors(self.run_id, k): i for i, k in enumerate(uavs)}
        self.all_rows = np.arange(len(uavs))
        self.impaired = self.uavs[0].node.link is not None
        self.pair = PolicyPair(scenario, labels, np.full(len(uavs), scenario.learning.td_lambda),
                               [make_rng(seed, "agent", k) for k in uavs])
        self.book = BeaconBook(len(uavs), n)
        self.alive = np.zeros(n + 1, dtype=bool)        # the agents' liveliness, by UAV id
        self.alive_version = 0
        self.own = np.zeros((len(uavs), n + 1), dtype=bool)
        self.own[np.arange(len(uavs)), uavs] = True
        self.policy_errors = np.zeros(len(uavs), dtype=np.int64)   # per row: decisions its policy failed
        self.done = False
        self.world_heard = time.monotonic()     # the last sensors or status from the world
        self.world_lost: str | None = None      # why the host gave up on its world
        self.clock = CLOCKS[scenario.run.clock](self)
        self._foreign_checked = -FOREIGN_STATUS_CHECK_S
        self._last_stats = 0.0
        for k, ckpt in resumes.items():
            self._restore(self.row_of[k], ckpt)
            log.info("UAV %d resumed from %s at cycle %d in %s (epsilon %.4f)", k, checkpoints[k], ckpt.step,
                     ckpt.mode, ckpt.epsilon)
        self.shared.watch_liveliness(keys.all_alive(self.run_id, "agent"), self._on_alive)
        # every beacon, its own UAVs' too (the reward leaves a UAV's own out)
        beacon_keys = keys.each_uav(self.run_id, "beacon", self.n)
        self.beacon_keys = set(beacon_keys)
        self.beacons = self.shared.subscribe(keys.all_uavs(self.run_id, "beacon"), Beacon, expected=beacon_keys,
                                             structs=True)
        self.shared.subscribe(keys.world_status(self.run_id), Status)
        self.sensors = [h.node.subscribe(keys.sensors(self.run_id, h.k), Sensors, structs=True) for h in self.uavs]
        for h in self.uavs:
            h.node.announce()

    @property
    def nodes(self) -> list[Node]:
        return [h.node for h in self.uavs] + [self.shared]

    def close(self) -> None:
        close_all(self.nodes, self.transport)

    # -- one UAV's state ----------------------------------------------------------------------------
    def _fresh(self, k: int, mode: str) -> PolicyPair:
        """UAV k's policy pair as it starts a phase: learning from zero (train), or greedy with a fresh generator
        and learning off (test, as the in-process test)."""
        s = self.scenario
        if mode == "train":
            return PolicyPair(s, self.labels, np.array([s.learning.td_lambda]), [make_rng(s.run.seed, "agent", k)])
        pair = PolicyPair(s, self.labels, np.array([0.0]), [make_rng(s.run.seed, "test-agent", k)])
        pair.learning = False
        pair.epsilon = np.zeros(1)        # greedy: what it acts with is what it reports
        return pair

    def _restore(self, i: int, ckpt: Checkpoint) -> None:
        """Carry on exactly where the checkpoint was saved: rule bases, exploration, generator, pending decisions."""
        h = self.uavs[i]
        p = self._fresh(h.k, ckpt.mode)
        p.motion.q, p.sensor.q = np.array([ckpt.q_motion]), np.array([ckpt.q_sensor])
        p.motion.trace, p.sensor.trace = np.array([ckpt.trace_motion]), np.array([ckpt.trace_sensor])
        h.train_epsilon = ckpt.epsilon
        if ckpt.mode == "train":
            p.epsilon = np.array([ckpt.epsilon])
        if ckpt.rng_state is not None:
            p.rngs[0].bit_generator.state = ckpt.rng_state
        p.last_reward = np.array([ckpt.last_reward])
        for learner, phi, episode in ((p.motion, ckpt.pending_motion, ckpt.episode_motion),
                                      (p.sensor, ckpt.pending_sensor, ckpt.episode_sensor)):
            if phi:
                learner.remember(np.array([phi]), np.array([episode]))
        h.mode, h.cycles, h.next_step = ckpt.mode, ckpt.step, ckpt.next_step
        self.pair.put(np.array([i]), p)

    def _enter_mode(self, i: int, mode: str, save: bool = True) -> None:
        """At the start of the test phase: learning off, greedy, a fresh generator (as the in-process test)."""
        h = self.uavs[i]
        if mode == h.mode:
            return
        if save:
            self.save(i)
        h.train_epsilon = float(self.pair.epsilon[i])
        h.mode = mode
        p = self._fresh(h.k, mode)
        p.motion.q, p.sensor.q = self.pair.motion.q[[i]].copy(), self.pair.sensor.q[[i]].copy()
        self.pair.put(np.array([i]), p)
        self.log.info("UAV %d: %s phase%s", h.k, mode, ": learning off, greedy" if mode == "test" else "")

    def _on_alive(self, key: str, alive: bool) -> None:
        k = keys.alive_uav(key, self.n)
        if k is not None:
            self.alive[k] = alive
            self.alive_version += 1

    # -- the loop -----------------------------------------------------------------------------------
    def run(self) -> None:
        """The one event loop: read the inbox, let the clock act, housekeeping; until stopped or the mission is
        done and no cycle is open. Open cycles are closed with what they have, then everything is saved."""
        while not self.stop.is_set() and not (self.done and self.clock.idle):
            self.shared.pump(self.clock.wait_s(), self._dispatch, bell=self._bell())
            self.clock.advance()
            self._housekeeping()
            if self._world_silent():
                break
        self.clock.close()
        for i in range(len(self.uavs)):
            self.save(i)

    def _bell(self) -> Source:
        """What the host waits on: the peers' beacons while a cycle is open, else the sensors of the last hosted
        UAV still waiting for them (the world sends a phase's sensors in UAV order: the last come last)."""
        row = self.clock.awaits_sensors()
        return self.beacons if row is None else self.sensors[row]

    def _world_silent(self) -> bool:
        """Whether the world has been silent for `run.world_silence_s` (gone, or cut off by a partition that
        outlasted it): then the host stops, saying so, and the process exits 5."""
        silence = self.scenario.run.world_silence_s
        quiet = time.monotonic() - self.world_heard
        if self.done or quiet < silence:
            return False
        last = max((h.last_step for h in self.uavs), default=-1)
        self.world_lost = (f"heard nothing from the world of run {self.run_id} for {quiet:.0f} s (run.world_silence_s "
                           f"{silence:g}); last cycle {last}: the mission did not finish here")
        self.log.error("UAVs %s: %s", uav_spec([h.k for h in self.uavs]), self.world_lost)
        return True

    def _dispatch(self, item: Received) -> None:
        msg = item.message
        row = self.row_of_sensors.get(item.key)       # sensors and beacons come as structs: told by their keys
        if row is not None:
            self.world_heard = time.monotonic()
            self.clock.on_sensors(row, msg)
        elif item.key in self.beacon_keys:
            self._on_beacon(item)
        elif isinstance(msg, Status):
            if msg.fingerprint != self.scenario.fingerprint:
                self._foreign_status(item.key)
                return                      # never acted on, whatever world sent it
            self.world_heard = time.monotonic()
            if msg.state == "done" and not self.done:
                self.log.info("mission done at cycle %d", msg.step)
                self.done = True

    def _on_beacon(self, item: Received) -> None:
        """Keep a peer's beacon once; each hosted UAV (not its sender) hears it through its own link model."""
        k, msg = keys.parse_uav(item.key)[1], item.message
        if not 1 <= k <= self.n:
            return
        if item.to is not None:                     # a delayed beacon reaching one hosted UAV now
            self.book.hear(item.to, k, msg.step)
            return
        self.book.keep(k, msg)
        if not self.impaired:
            self.book.hear(slice(None), k, msg.step)
            return
        for i, h in enumerate(self.uavs):
            if h.k == k:
                continue
            delay = h.node.link_delay(item.key)
            if delay is None:
                continue
            if delay > 0:
                h.node.delay(Received(item.key, msg, to=i), delay)
            else:
                self.book.hear(i, k, msg.step)

    def sense(self, i: int, msg: Sensors) -> None:
        """Take in a sensor message the clock acts on: a move for a cycle already begun means the world went back
        (it was restarted); the test phase starts with the first test message."""
        if msg.phase == MOVE and msg.step <= self.uavs[i].last_step:
            self._rewind(i, msg.step)
        self._enter_mode(i, msg.mode)

    def _rewind(self, i: int, step: int) -> None:
        """The world went back to cycle `step` (it was restarted from its checkpoint): reload this UAV's own
        checkpoint of that same cycle if it has one (then the mission goes on exactly as if nothing had happened),
        else go on with what it has learned since. The world may have died before writing the checkpoint the
        agents already wrote, so the one before it is kept too."""
        h = self.uavs[i]
        candidates = [h.checkpoint, previous_path(h.checkpoint)] if h.checkpoint else []
        ckpt = next((c for c in (load_checkpoint(p) for p in candidates if p.is_file()) if c.next_step == step), None)
        if ckpt is not None:
            self._restore(i, ckpt)
            self.log.warning("UAV %d: the world went back to cycle %d: reloaded my checkpoint of that cycle", h.k,
                             step)
        else:
            self.log.warning("UAV %d: the world went back to cycle %d (I was at %d) and I have no checkpoint of that "
                             "cycle: going on with what I learned since", h.k, step, h.last_step)
        h.last_step, h.moved_at = step - 1, None
        self.book.forget(i)

    def _foreign_status(self, key: str) -> None:
        """A Status of another scenario on this run is dropped; if the world then answers with another scenario
        too (asked at most every few seconds), this process is in the wrong mission (MismatchError)."""
        self.shared.reject(key, "a status of another scenario")
        now = time.monotonic()
        if now - self._foreign_checked < FOREIGN_STATUS_CHECK_S:
            return
        self._foreign_checked = now
        info = self.shared.query_json(keys.world_info(self.run_id), WORLD_INFO_TIMEOUT_S)
        if info is not None:
            check_world_info(self.scenario, info, f"agent {self.uavs[0].k}")

    # -- the three steps of a cycle, for the hosted UAVs ready together -------------------------------
    def _by_mode(self, batch: Batch) -> Iterator[tuple[np.ndarray, PolicyPair, list[int]]]:
        """Per phase (train, test) of the batch: its rows, their policies as one pair (to use, then written back
        when the loop body is done) and their positions in the batch. A batch of every row in order, all in one
        phase (a lone agent's, a lockstep host's), is the pair itself: no copies."""
        modes = {self.uavs[i].mode for i, _ in batch}
        if len(modes) == 1 and len(batch) == len(self.uavs) and all(i == j for j, (i, _) in enumerate(batch)):
            self.pair.learning = modes.pop() == "train"
            yield self.all_rows, self.pair, list(range(len(batch)))
            return
        for mode in ("train", "test"):
            where = [j for j, (i, _) in enumerate(batch) if self.uavs[i].mode == mode]
            if not where:
                continue
            rows = np.array([batch[j][0] for j in where])
            sub = self.pair.take(rows)
            sub.learning = mode == "train"
            yield rows, sub, where
            self.pair.put(rows, sub)

    def decide_move(self, batch: Batch) -> None:
        for _, sub, where in self._by_mode(batch):
            chosen = [batch[j] for j in where]
            destinations = sub.decide_move(observations([m for _, m in chosen], MOVE, [self.uavs[i].k for i, _ in chosen]))
            commands = []
            for (i, m), destination in zip(chosen, destinations.tolist()):
                h = self.uavs[i]
                commands.append(h.node.prepare(keys.cmd(self.run_id, h.k), Command, m.step, m.sim_time,
                                               {"phase": MOVE, "destination": destination, "aim": -1}))
                h.moved_at = h.last_step = m.step
            put_all(commands)

    def decide_align(self, batch: Batch) -> None:
        for _, sub, where in self._by_mode(batch):
            chosen = [batch[j] for j in where]
            aims = sub.decide_align(observations([m for _, m in chosen], ALIGN, [self.uavs[i].k for i, _ in chosen]))
            messages = []
            for j, ((i, m), aim) in enumerate(zip(chosen, aims.tolist())):
                h, pos = self.uavs[i], m.own_pos
                messages.append(h.node.prepare(keys.cmd(self.run_id, h.k), Command, m.step, m.sim_time,
                                               {"phase": ALIGN, "destination": pos, "aim": aim}))
                messages.append(h.node.prepare(keys.beacon(self.run_id, h.k), Beacon, m.step, m.sim_time,
                                               {"pos": pos, "aim": aim,
                                                "tracked": sub.target_ids[j, sub.tracked[j]].tolist()}))
                h.last_step = m.step
            put_all(messages)

    def finish_cycle(self, batch: Batch, counted: np.ndarray) -> None:
        """The reward of each UAV of the batch from the beacons of the peers `counted` (len(batch), n + 1) marks
        that are within radio range of this cycle's location, as the in-process runner counts them."""
        rows = np.array([i for i, _ in batch])
        own_pos = np.array([m.own_pos for _, m in batch])
        every = self.scenario.run.checkpoint_every
        for _, sub, where in self._by_mode(batch):
            peers = self.book.announced(rows[where], counted[where], own_pos[where], self.scenario.link.comm_range,
                                        sub.target_ids)
            rewards = sub.end_cycle(peers).tolist()
            learned = zip(rewards, sub.epsilon.tolist(), sub.sensor.q.tolist(), sub.motion.q.tolist(),
                          sub.sensor.last_delta.tolist(), sub.motion.last_delta.tolist())
            messages = []
            for b, (reward, epsilon, q_sensor, q_motion, td_sensor, td_motion) in zip(where, learned):
                i, m = batch[b]
                h = self.uavs[i]
                messages.append(h.node.prepare(keys.learning(self.run_id, h.k), Learning, m.step, m.sim_time,
                                               {"mode": h.mode, "reward": reward, "epsilon": epsilon,
                                                "q_sensor": q_sensor, "q_motion": q_motion, "td_sensor": td_sensor,
                                                "td_motion": td_motion}))
                h.cycles += h.mode == "train"
                h.next_step = m.step + 1
                h.reward = reward
            put_all(messages)
        for i, m in batch:
            if (m.step + 1) % every == 0:     # at the world's checkpoints' cycles
                self.save(i)

    # -- checkpoints and stats ------------------------------------------------------------------------
    def save(self, i: int) -> None:
        """Checkpoint everything UAV row i's next cycle needs (call it between its cycles)."""
        h, p, s = self.uavs[i], self.pair, self.scenario
        if h.checkpoint is None:
            return
        epsilon = float(p.epsilon[i]) if h.mode == "train" else h.train_epsilon
        pending = {f"pending_{name}": tuple(map(float, learner.last_phi[i])) if learner.pending[i] else ()
                   for name, learner in (("motion", p.motion), ("sensor", p.sensor))}
        state = dict(mode=h.mode, next_step=h.next_step, rng_state=p.rngs[i].bit_generator.state,
                     last_reward=float(p.last_reward[i]),
                     episode_motion=int(p.motion.episode[i]), episode_sensor=int(p.sensor.episode[i]), **pending)
        try:
            save_checkpoint(Checkpoint.of(s, h.k, self.run_id, h.cycles, epsilon, p.motion.q[i], p.sensor.q[i],
                                          p.motion.trace[i], p.sensor.trace[i], **state),
                            h.checkpoint, keep_previous=True)
        except OSError as exc:
            if exc.errno not in DISK_FULL:
                raise
            self.log.error("UAV %d: cannot save %s (%s); learning goes on, the last saved checkpoint stays", h.k,
                           h.checkpoint, exc.strerror)

    def publish_final_stats(self) -> None:
        """Last NodeStats before closing, so the recorder can compare complete counts."""
        self._housekeeping(force=True)

    def _housekeeping(self, force: bool = False) -> None:
        """Each hosted UAV's NodeStats about once a second; the first one's also count what the process receives
        once for all of them (beacons, status)."""
        now = time.monotonic()
        if not force and now - self._last_stats < STATS_INTERVAL_S:
            return
        self._last_stats = now
        for i, h in enumerate(self.uavs):
            start, steps = h.stats_window
            step = max(h.last_step, 0)
            h.node.publish_stats(h.mode, step, step * self.scenario.world.step_s,
                                 (step - steps) / max(now - start, 1e-9), h.reward,
                                 also=self.shared if i == 0 else None, policy_errors=int(self.policy_errors[i]))
            h.stats_window = (now, step)


def load_resumes(scenario: Scenario, run: str, checkpoints: dict[int, Path | None],
                 log: logging.Logger) -> tuple[dict[int, Checkpoint], dict[int, str]]:
    """The checkpoints the hosted UAVs resume from, and why the UAVs whose checkpoint is broken or not theirs
    cannot run (each such UAV is left out alone; a lone agent's refusal is the process's)."""
    resumes: dict[int, Checkpoint] = {}
    refused: dict[int, str] = {}
    for k, path in checkpoints.items():
        if path is None or not path.is_file():
            continue
        try:
            ckpt = load_checkpoint(path)
            check_fits(ckpt, path, scenario, k, run)
        except (CheckpointError, MismatchError) as exc:
            if len(checkpoints) == 1:
                raise
            refused[k] = str(exc)
            log.error("UAV %d is left out of this process: %s", k, exc)
            continue
        resumes[k] = ckpt
    return resumes, refused


def main(scenario: Scenario, run: str, uavs: list[int], connect: str, checkpoints: dict[int, Path | None],
         stop: threading.Event, log: logging.Logger, decision_delay_s: float = 0.0, certs: Path | None = None,
         policy: Policy | None = None) -> int:
    """Run the hosted UAVs until the mission is done or stopped: with our fuzzy learner, or with `policy` (any
    other policy of the policy interface). Exit 2 if a hosted UAV had to be left out (the others ran)."""
    labels = load_labels(scenario)             # bad input fails here, before the router is contacted
    resumes, refused = load_resumes(scenario, run, checkpoints, log) if policy is None else ({}, {})
    hosted = [k for k in uavs if k not in refused]
    if not hosted:
        raise CheckpointError("no UAV of this process can run: " + "; ".join(refused.values()))
    identity = keys.identity_of(uavs)
    config = load_config("client", connect=[connect], certs=certs, identity=identity)
    session = open_session(config, identity, stop)
    run_host(scenario, ZenohTransport(session), run, hosted, labels, checkpoints, resumes, stop, log, decision_delay_s,
             policy)
    return 2 if refused else 0


def run_host(scenario: Scenario, transport: Transport, run: str, uavs: list[int], labels: PolicyLabels,
             checkpoints: dict[int, Path | None], resumes: dict[int, Checkpoint], stop: threading.Event,
             log: logging.Logger, decision_delay_s: float = 0.0, policy: Policy | None = None) -> None:
    """The hosted UAVs on a transport (zenoh, or common.transport.MemoryTransport: no router): they join once the
    world's scenario is checked, run until the mission is done or they are stopped, then publish their final
    stats; the transport is closed at the end. With `policy` they fly it instead of the fuzzy learner."""
    probe = Node(transport, run, "host", "probe", Limits.of(scenario), owns_transport=False)
    try:
        joined = await_world_scenario(probe, scenario, f"agent {uavs[0]}", stop, log)
    except PrlError:
        transport.close()
        raise
    finally:
        probe.close(linger=False)
    if not joined:
        transport.close()
        return
    if policy is None:
        host = AgentHost(scenario, transport, uavs, labels, checkpoints, resumes, stop, log, decision_delay_s, run)
    else:
        from agent.policy_host import PolicyHost  # it builds on AgentHost, defined here

        host = PolicyHost(scenario, transport, uavs, labels, policy, stop, log, decision_delay_s, run)
    try:
        host.run()
        host.publish_final_stats()
    finally:
        host.close()
    if host.world_lost:
        raise WorldLost(host.world_lost)


def await_world_scenario(node: Node, scenario: Scenario, who: str, stop: threading.Event, log: logging.Logger) -> bool:
    """Wait for the world's info (it may start later) and refuse to join another scenario's mission
    (MismatchError naming every differing field); False if stopped first."""
    waited, deadline = False, time.monotonic() + scenario.run.world_silence_s
    while not stop.is_set():
        info = node.query_json(keys.world_info(node.run), WORLD_INFO_TIMEOUT_S)
        if info is not None:
            check_world_info(scenario, info, who)
            return True
        if time.monotonic() > deadline:
            raise WorldLost(f"{who}: no world of run {node.run} answered within {scenario.run.world_silence_s:g} s "
                            f"(run.world_silence_s)")
        if not waited:
            log.info("waiting for the world of run %s to answer", node.run)
            waited = True
        stop.wait(WORLD_INFO_TIMEOUT_S)
    return False


def agent_node(transport: Any, scenario: Scenario, run: str, k: int) -> Node:
    """UAV k's node on a zenoh session or any Transport, publishing as agent k (tests use it as a plain listener)."""
    return Node(transport, run, "agent", k, Limits.of(scenario), scenario.link, make_rng(scenario.run.seed, "link", k))
