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
reward, and saves its rule bases to a checkpoint every `run.checkpoint_every` cycles and on exit. One event loop
(`AgentNode.run`) reads the inbox; the clock is a strategy (agent/clocks.py). A peer's beacon is heard if it is
within `link.comm_range` of this UAV's location when the cycle's reward is computed, as in the in-process runner.
"""

from __future__ import annotations

import logging
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from agent.checkpoint import Checkpoint, check_fits, load_checkpoint, previous_path, save_checkpoint
from agent.clocks import CLOCKS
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
        self.clock = CLOCKS[scenario.run.clock](self)
        self.moved_at: int | None = None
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
        """The one event loop: read the inbox, let the clock act, housekeeping; until stopped or the mission is
        done and no cycle is open. An open cycle is closed with what it has, then everything is saved."""
        while not self.stop.is_set() and not (self.done and self.clock.idle):
            self.node.pump(self.clock.wait_s(), self._dispatch)
            self.clock.advance()
            self._housekeeping()
        self.clock.close()
        self.save()

    def _dispatch(self, item: Received) -> None:
        msg = item.message
        if isinstance(msg, Beacon):
            k = keys.parse_uav(item.key)[1]
            if k != self.k and 1 <= k <= self.n:
                self.beacons[k] = msg
        elif isinstance(msg, Sensors):
            self.clock.on_sensors(msg)
        elif isinstance(msg, Status):
            if msg.fingerprint != self.scenario.fingerprint:
                self._foreign_status(item.key)
                return                      # never acted on, whatever world sent it
            if msg.state == "done":
                self.log.info("mission done at cycle %d", msg.step)
                self.done = True

    def sense(self, msg: Sensors) -> None:
        """Take in a sensor message the clock acts on: a move for a cycle already begun means the world went back
        (it was restarted); the test phase starts with the first test message."""
        if msg.phase == MOVE and msg.step <= self.last_step:
            self._rewind(msg.step)
        self._enter_mode(msg.mode)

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
        self.last_step, self.moved_at, self.beacons = step - 1, None, {}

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

    # -- the three steps of a cycle ------------------------------------------------------------------
    def decide_move(self, msg: Sensors) -> None:
        destination = self.pair.decide_move(observation(msg, MOVE, self.k))[0]
        self.node.publish(keys.cmd(self.node.run, self.k), Command, msg.step, msg.sim_time, phase=MOVE,
                          destination=destination, aim=-1)
        self.moved_at = msg.step
        self.last_step = msg.step

    def decide_align(self, msg: Sensors) -> None:
        aim = int(self.pair.decide_align(observation(msg, ALIGN, self.k))[0])
        run, p = self.node.run, self.pair
        self.node.publish(keys.cmd(run, self.k), Command, msg.step, msg.sim_time, phase=ALIGN,
                          destination=msg.own_pos, aim=aim)
        self.node.publish(keys.beacon(run, self.k), Beacon, msg.step, msg.sim_time, pos=msg.own_pos, aim=aim,
                          tracked=p.target_ids[0, p.tracked[0]])
        self.last_step = msg.step

    def finish_cycle(self, msg: Sensors, heard_peers: list[int]) -> None:
        """The reward from the beacons of `heard_peers` within radio range of this cycle's location, as the
        in-process runner counts them."""
        p, limit = self.pair, self.scenario.link.comm_range
        beacons = [self.beacons[k].tracked for k in heard_peers                 # ids unique: checked when decoded
                   if np.hypot(*(self.beacons[k].pos - msg.own_pos)) <= limit]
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
