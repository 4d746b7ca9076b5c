"""The agent node (`prl agent --uav K`): one UAV's brain as a process, on any machine that reaches a router.

Publishes:  prl/{run}/uav/{k}/cmd (Command), prl/{run}/uav/{k}/beacon (Beacon),
            prl/{run}/uav/{k}/learning (Learning, every cycle), prl/{run}/stats/agent/{k} (NodeStats)
Subscribes: prl/{run}/uav/{k}/sensors (Sensors), prl/{run}/uav/*/beacon (peers' Beacons),
            prl/{run}/world/status (Status), liveliness prl/{run}/alive/agent/*
Queries:    prl/{run}/world/info (the world's scenario fingerprint and resolved TOML)
Liveliness: prl/{run}/alive/agent/{k}

Before it declares its token it asks the world for its scenario (prl/{run}/world/info) and refuses to join
another scenario's mission (exit 2, naming every differing field); a checkpoint it resumes from must be its
own (UAV, run, scenario). It decides from its own sensor messages and its peers' beacons only, computes its own
reward, and saves its rule bases to a checkpoint every `run.checkpoint_every` cycles and on exit.
"""

from __future__ import annotations

import logging
import threading
import time
from collections import deque
from pathlib import Path
from typing import Any

import numpy as np

from agent.checkpoint import Checkpoint, check_fits, load_checkpoint, previous_path, save_checkpoint
from agent.labels import load_labels
from agent.policy import PolicyLabels, PolicyPair, announced_counts
from common import keys
from common.bus import Node, Received, load_config, open_session
from common.config import Scenario, check_world_info
from common.errors import DISK_FULL
from common.messages import Beacon, Command, Learning, Limits, Sensors, Status
from common.observation import ALIGN, MOVE, Observation, single
from common.rng import make_rng

STATS_INTERVAL_S = 1.0
ASYNC_BEACON_MAX_AGE = 2  # cycles: an older peer beacon no longer counts towards M_n
WORLD_INFO_TIMEOUT_S = 0.5
FOREIGN_STATUS_CHECK_S = 5.0


def observation(msg: Sensors, phase: str, k: int) -> Observation:
    """The Observation (A = 1) that UAV k's sensor message carries (a listing of UAV k itself is ignored)."""
    peers = msg.uav_ids != k - 1
    return single(phase, msg.step, msg.episode, msg.own_pos, msg.uav_ids[peers], msg.uav_pos[peers],
                  msg.target_ids, msg.target_pos, msg.target_values)


class AgentNode:
    """UAV k's policy pair driven by messages."""

    def __init__(self, scenario: Scenario, node: Node, k: int, labels: PolicyLabels, checkpoint: Path | None,
                 resume: Checkpoint | None, stop: threading.Event, log: logging.Logger, decision_delay_s: float = 0.0):
        self.scenario, self.node, self.k, self.stop, self.log = scenario, node, k, stop, log
        self.n = scenario.world.n_uavs
        self.checkpoint_path = checkpoint
        self.decision_delay_s = decision_delay_s
        self.labels = labels
        self.pair = PolicyPair(scenario, self.labels, np.array([scenario.learning.td_lambda]),
                               [make_rng(scenario.run.seed, "agent", k)])
        self.mode = "train"
        self.train_epsilon = scenario.learning.epsilon_start
        self.cycles = 0
        self.next_step = -1                   # the world cycle after the last one this agent finished
        self.last_step = -1
        self.peers_alive: set[int] = set()
        self.beacons: dict[int, Beacon] = {}
        self.done = False
        self.reward = 0.0
        self.own_pos: np.ndarray | None = None
        self.deferred: deque[Received] = deque()
        self._moved_at: int | None = None
        self._foreign_checked = -FOREIGN_STATUS_CHECK_S
        self._last_stats = 0.0
        self._stats_window = (time.monotonic(), 0)
        if resume is not None:
            self._restore(resume)
            log.info("resumed from %s at cycle %d in %s (epsilon %.4f)", checkpoint, resume.step, resume.mode,
                     resume.epsilon)
        run = node.run
        node.watch_liveliness(keys.all_alive(run, "agent"), self._on_alive)
        node.subscribe(keys.sensors(run, k), Sensors)
        node.subscribe(keys.all_uavs(run, "beacon"), Beacon, remote_only=True)   # not its own
        node.subscribe(keys.world_status(run), Status)
        node.announce()

    def _restore(self, ckpt: Checkpoint) -> None:
        """Carry on exactly where the checkpoint was saved: rule bases, exploration, generator, pending decisions."""
        self.mode = "train"
        self.pair = PolicyPair(self.scenario, self.labels, np.array([self.scenario.learning.td_lambda]),
                               [make_rng(self.scenario.run.seed, "agent", self.k)])
        if ckpt.mode == "test":
            self._enter_mode("test", save=False)
        p = self.pair
        p.motion.q, p.sensor.q = np.array([ckpt.q_motion]), np.array([ckpt.q_sensor])
        p.motion.trace, p.sensor.trace = np.array([ckpt.trace_motion]), np.array([ckpt.trace_sensor])
        self.train_epsilon = ckpt.epsilon
        if ckpt.mode == "train":
            p.epsilon = np.array([ckpt.epsilon])
        if ckpt.rng_state is not None:
            p.rngs[0].bit_generator.state = ckpt.rng_state
        p.last_reward = np.array([ckpt.last_reward])
        for learner, phi, episode in ((p.motion, ckpt.pending_motion, ckpt.episode_motion),
                                      (p.sensor, ckpt.pending_sensor, ckpt.episode_sensor)):
            if phi:
                learner.remember(np.array([phi]), np.array([episode]))
        self.cycles, self.next_step = ckpt.step, ckpt.next_step

    def _on_alive(self, key: str, alive: bool) -> None:
        parsed = keys.parse_alive(key)
        if parsed and parsed[2].isdigit() and int(parsed[2]) != self.k:
            (self.peers_alive.add if alive else self.peers_alive.discard)(int(parsed[2]))

    # -- the loop -----------------------------------------------------------------------------------
    def run(self) -> None:
        lockstep = self.scenario.run.clock == "lockstep"
        while not self.stop.is_set() and not self.done:
            item = self.deferred.popleft() if self.deferred else self.node.next(0.1)
            if item is not None:
                self._dispatch(item, lockstep)
            self._housekeeping()
        self.save()

    def _dispatch(self, item: Received, lockstep: bool) -> None:
        msg = item.message
        if isinstance(msg, Beacon):
            self._store_beacon(item)
        elif isinstance(msg, Status):
            if msg.fingerprint != self.scenario.fingerprint:
                self._foreign_status(item.key)
                return                      # never acted on, whatever world sent it
            if msg.state == "done":
                self.log.info("mission done at cycle %d", msg.step)
                self.done = True
        elif isinstance(msg, Sensors):
            if msg.phase == MOVE and msg.step <= self.last_step:     # a cycle it has begun already: the world
                self._rewind(msg.step)                                # went back (it was restarted)
            self.own_pos = msg.own_pos
            self._enter_mode(msg.mode)
            if lockstep:
                self._lockstep_sensors(msg)
            else:
                self._async_sensors(msg)

    def _rewind(self, step: int) -> None:
        """The world went back to cycle `step` (it was restarted from its checkpoint): reload this agent's own
        checkpoint of that same cycle if it has one (then the mission goes on exactly as if nothing had happened),
        else go on with what it has learned since. The world may have died before writing the checkpoint the
        agents already wrote, so the one before it is kept too."""
        candidates = [self.checkpoint_path, previous_path(self.checkpoint_path)] if self.checkpoint_path else []
        ckpt = next((c for c in (load_checkpoint(p) for p in candidates if p.is_file()) if c.next_step == step), None)
        if ckpt is not None:
            self._restore(ckpt)
            self.log.warning("the world went back to cycle %d: reloaded my checkpoint of that cycle", step)
        else:
            self.log.warning("the world went back to cycle %d (I was at %d) and I have no checkpoint of that cycle: "
                             "going on with what I learned since", step, self.last_step)
        self.last_step, self._moved_at, self.beacons = step - 1, None, {}

    def _foreign_status(self, key: str) -> None:
        """A Status of another scenario on this run is dropped; if the world then answers with another scenario
        too (asked at most every few seconds), this agent is in the wrong mission (MismatchError)."""
        self.node.reject(key, "a status of another scenario")
        now = time.monotonic()
        if now - self._foreign_checked < FOREIGN_STATUS_CHECK_S:
            return
        self._foreign_checked = now
        info = self.node.query_json(keys.world_info(self.node.run), WORLD_INFO_TIMEOUT_S)
        if info is not None:
            check_world_info(self.scenario, info, f"agent {self.k}")

    def _store_beacon(self, item: Received) -> None:
        k = keys.parse_uav(item.key)[1]
        if k == self.k or not 1 <= k <= self.n:
            return
        if self.own_pos is not None and np.hypot(*(item.message.pos - self.own_pos)) > self.scenario.link.comm_range:
            return  # out of radio range: not heard
        self.beacons[k] = item.message

    def _enter_mode(self, mode: str, save: bool = True) -> None:
        """At the start of the test phase: learning off, greedy, a fresh generator (as the in-process test)."""
        if mode == self.mode:
            return
        if save:
            self.save()
        self.train_epsilon = float(self.pair.epsilon[0])
        self.mode = mode
        q_motion, q_sensor = self.pair.motion.q, self.pair.sensor.q
        self.pair = PolicyPair(self.scenario, self.labels, np.array([0.0]),
                               [make_rng(self.scenario.run.seed, "test-agent", self.k)])
        self.pair.motion.q, self.pair.sensor.q = q_motion.copy(), q_sensor.copy()
        self.pair.learning = False
        self.pair.epsilon = np.zeros(1)        # greedy: what it acts with is what it reports
        self.log.info("test phase: learning off, greedy")

    # -- lockstep: move, align, wait for the peers' beacons, reward ---------------------------------
    def _lockstep_sensors(self, msg: Sensors) -> None:
        if msg.phase == MOVE:
            self._decide_move(msg)
            return
        self._decide_align(msg)
        self._await_beacons(msg.step, {k for k in range(1, self.n + 1) if msg.team[k - 1]})
        self._finish_cycle(msg, [k for k, b in self.beacons.items() if b.step == msg.step])

    def _await_beacons(self, step: int, team: set[int]) -> None:
        """Wait for this cycle's beacon from every live peer of the cycle's team (or the timeout); keep other
        messages for later."""
        deadline = time.monotonic() + self.scenario.run.lockstep_timeout_s
        while not self.stop.is_set():
            missing = {k for k in self.peers_alive & team if k not in self.beacons or self.beacons[k].step < step}
            if not missing:
                return
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                self.log.warning("cycle %d: no beacon from peers %s; computing the reward without them", step,
                                 sorted(missing))
                return
            item = self.node.next(min(remaining, 0.1))
            if item is None:
                continue
            if isinstance(item.message, Beacon):
                self._store_beacon(item)
            else:
                self.deferred.append(item)

    # -- async: each sensor message closes the previous cycle (align + reward) and starts a new one -
    def _async_sensors(self, msg: Sensors) -> None:
        latest = msg
        while True:  # skip to the newest sensor message, keep everything else
            item = self.node.next(0.0)
            if item is None:
                break
            if isinstance(item.message, Sensors):
                latest = item.message
            elif isinstance(item.message, Beacon):
                self._store_beacon(item)
            else:
                self.deferred.append(item)
        if latest.step <= self.last_step:
            return
        if self.decision_delay_s and self.stop.wait(self.decision_delay_s):
            return
        if self._moved_at is not None:
            self._decide_align(latest)
            heard = [k for k, b in self.beacons.items()
                     if k in self.peers_alive and b.step >= latest.step - ASYNC_BEACON_MAX_AGE]
            self._finish_cycle(latest, heard)
        self._decide_move(latest)

    # -- the three steps of a cycle ------------------------------------------------------------------
    def _decide_move(self, msg: Sensors) -> None:
        destination = self.pair.decide_move(observation(msg, MOVE, self.k))[0]
        self.node.publish(keys.cmd(self.node.run, self.k), Command, msg.step, msg.sim_time, phase=MOVE,
                          destination=destination, aim=-1)
        self._moved_at = msg.step
        self.last_step = msg.step

    def _decide_align(self, msg: Sensors) -> None:
        aim = int(self.pair.decide_align(observation(msg, ALIGN, self.k))[0])
        run, p = self.node.run, self.pair
        self.node.publish(keys.cmd(run, self.k), Command, msg.step, msg.sim_time, phase=ALIGN,
                          destination=msg.own_pos, aim=aim)
        self.node.publish(keys.beacon(run, self.k), Beacon, msg.step, msg.sim_time, pos=msg.own_pos, aim=aim,
                          tracked=p.target_ids[0, p.tracked[0]])
        self.last_step = msg.step

    def _finish_cycle(self, msg: Sensors, heard_peers: list[int]) -> None:
        p = self.pair
        beacons = [self.beacons[k].tracked for k in heard_peers]        # ids unique: checked when decoded
        reward = float(p.end_cycle(announced_counts(p.target_ids, beacons, self.scenario.world.n_targets))[0])
        self.node.publish(keys.learning(self.node.run, self.k), Learning, msg.step, msg.sim_time, mode=self.mode,
                          reward=reward, epsilon=float(p.epsilon[0]), q_sensor=p.sensor.q[0], q_motion=p.motion.q[0],
                          td_sensor=float(p.sensor.last_delta[0]), td_motion=float(p.motion.last_delta[0]))
        self.cycles += self.mode == "train"
        self.next_step = msg.step + 1
        self.reward = reward
        if (msg.step + 1) % self.scenario.run.checkpoint_every == 0:    # at the world's checkpoints' cycles
            self.save()

    # -- checkpoints and stats ------------------------------------------------------------------------
    def save(self) -> None:
        """Checkpoint everything the next cycle needs (call it between cycles)."""
        if self.checkpoint_path is None:
            return
        p, s = self.pair, self.scenario
        epsilon = float(p.epsilon[0]) if self.mode == "train" else self.train_epsilon
        pending = {f"pending_{name}": tuple(learner.last_phi[0]) if learner.pending[0] else ()
                   for name, learner in (("motion", p.motion), ("sensor", p.sensor))}
        state = dict(mode=self.mode, next_step=self.next_step, rng_state=p.rngs[0].bit_generator.state,
                     last_reward=float(p.last_reward[0]),
                     episode_motion=int(p.motion.episode[0]), episode_sensor=int(p.sensor.episode[0]), **pending)
        try:
            save_checkpoint(Checkpoint.of(s, self.k, self.node.run, self.cycles, epsilon, p.motion.q[0],
                                          p.sensor.q[0], p.motion.trace[0], p.sensor.trace[0], **state),
                            self.checkpoint_path, keep_previous=True)
        except OSError as exc:
            if exc.errno not in DISK_FULL:
                raise
            self.log.error("cannot save %s (%s); learning goes on, the last saved checkpoint stays",
                           self.checkpoint_path, exc.strerror)

    def publish_final_stats(self) -> None:
        """Last NodeStats before closing, so the recorder can compare complete counts."""
        self._housekeeping(force=True)

    def _housekeeping(self, force: bool = False) -> None:
        now = time.monotonic()
        if force or now - self._last_stats >= STATS_INTERVAL_S:
            start, steps = self._stats_window
            step = max(self.last_step, 0)
            self.node.publish_stats(self.mode, step, step * self.scenario.world.step_s,
                                    (step - steps) / max(now - start, 1e-9), self.reward)
            self._stats_window = (now, step)
            self._last_stats = now


def main(scenario: Scenario, run: str, k: int, connect: str, checkpoint: Path | None, stop: threading.Event,
         log: logging.Logger, decision_delay_s: float = 0.0, certs: Path | None = None) -> int:
    labels = load_labels(scenario)             # bad input fails here, before the router is contacted
    resume = None
    if checkpoint is not None and checkpoint.is_file():
        resume = load_checkpoint(checkpoint)
        check_fits(resume, checkpoint, scenario, k, run)
    config = load_config("client", connect=[connect], certs=certs, identity=f"agent-{k}")
    session = open_session(config, f"agent {k}", stop)
    with agent_node(session, scenario, run, k) as node:
        run_agent(scenario, node, k, labels, checkpoint, resume, stop, log, decision_delay_s)
    return 0


def agent_node(transport: Any, scenario: Scenario, run: str, k: int) -> Node:
    """UAV k's node on a zenoh session or any Transport (common.transport.MemoryTransport: no router)."""
    return Node(transport, run, "agent", k, Limits.of(scenario), scenario.link, make_rng(scenario.run.seed, "link", k))


def run_agent(scenario: Scenario, node: Node, k: int, labels: PolicyLabels, checkpoint: Path | None,
              resume: Checkpoint | None, stop: threading.Event, log: logging.Logger, decision_delay_s: float = 0.0) -> None:
    """UAV k's agent on an open node: joins once the world's scenario is checked, runs until the mission is done or
    it is stopped, then publishes its final stats."""
    if not await_world_scenario(node, scenario, f"agent {k}", stop, log):
        return
    agent = AgentNode(scenario, node, k, labels, checkpoint, resume, stop, log, decision_delay_s)
    agent.run()
    agent.publish_final_stats()


def await_world_scenario(node: Node, scenario: Scenario, who: str, stop: threading.Event, log: logging.Logger) -> bool:
    """Wait for the world's info (it may start later) and refuse to join another scenario's mission
    (MismatchError naming every differing field); False if stopped first."""
    waited = False
    while not stop.is_set():
        info = node.query_json(keys.world_info(node.run), WORLD_INFO_TIMEOUT_S)
        if info is not None:
            check_world_info(scenario, info, who)
            return True
        if not waited:
            log.info("waiting for the world of run %s to answer", node.run)
            waited = True
        stop.wait(WORLD_INFO_TIMEOUT_S)
    return False
