"""The agent node (`prl agent --uav K`, or an agent host: `--uav 1-100`, `--uav 1,4,7-9`): the brains of one or
many UAVs in one process, on any machine that reaches a router.

The process's traffic goes as one bundle per kind and step, a row per UAV, on its own keys ({uavs}: the UAVs it
carries, `3` for a lone agent, `1-500` for a host):
Publishes:  prl/{run}/uav/{uavs}/cmd (CommandBundle), prl/{run}/uav/{uavs}/beacon (BeaconBundle),
            prl/{run}/uav/{uavs}/learning (LearningBundle, every cycle), prl/{run}/stats/host/{uavs} (NodeStats,
            with each UAV's counters)
Subscribes: prl/{run}/uav/{uavs}/sensors (SensorsBundle), prl/{run}/uav/*/beacon (every process's BeaconBundle, its
            own too: decoded once, each row then heard by each hosted UAV through its own link model),
            prl/{run}/world/status (Status), liveliness prl/{run}/alive/agent/*
Liveliness: prl/{run}/alive/host/{uavs} (the world sends its sensors there), prl/{run}/alive/agent/{k} per UAV
Queries:    prl/{run}/world/info (the world's scenario fingerprint and resolved TOML)

Before its UAVs declare their tokens it asks the world for its scenario and refuses to join another scenario's
mission (exit 2, naming every differing field). Each hosted UAV is a full agent of its own: its own rows (its id in
each), liveliness token, generator, link model, checkpoint (which must be its own: UAV, run, scenario) and counters.
It decides from its own sensor rows and the beacon rows that reached it only (its process peers' beacons come back over the bus
like everyone's), computes its own reward, and saves its rule bases every `run.checkpoint_every` cycles and on
exit. What the host adds is batching: the UAVs that are ready at the same moment decide together. One event loop
(`AgentHost.run`) reads the inbox; the clock (agent/clocks.py) and the brain (agent/brain.py: the fuzzy learner of
agent/fuzzy_brain.py, or any policy through agent/policy_brain.py) are strategies. A peer's beacon is heard if it
is within `link.comm_range` of the UAV's location when the cycle's reward is computed, as in the in-process runner.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from agent.beacons import BeaconBook
from agent.brain import Batch, Brain, SensorStruct
from agent.checkpoint import Checkpoint, check_fits, load_checkpoint
from agent.clocks import AGENT_CLOCKS
from agent.fuzzy_brain import FuzzyBrain
from agent.fuzzy_pair import PolicyLabels
from agent.labels import load_labels
from agent.policy_brain import PolicyBrain
from common import keys
from common.config import Scenario, check_world_info
from common.decision import Policy
from common.errors import CheckpointError, ExitCode, MismatchError, PrlError, WorldLost
from common.inbox import Inbox, Received, Source
from common.keys import uav_spec
from common.messages import BeaconBundle, Bundle, CommandBundle, LearningBundle, Limits, SensorsBundle, Status
from common.node import Node, close_all
from common.observation import MOVE
from common.rng import make_rng
from common.transport import Publisher, Transport
from common.zenoh_config import load_config
from common.zenoh_session import ZenohTransport, open_session

STATS_INTERVAL_S = 1.0
WORLD_INFO_TIMEOUT_S = 0.5
FOREIGN_STATUS_CHECK_S = 5.0


@dataclass
class Hosted:
    """One hosted UAV's own part: its node (keys, identity, link model, counters) and where it stands."""

    k: int
    node: Node
    checkpoint: Path | None
    mode: str = "train"
    cycles: int = 0
    next_step: int = -1                   # the world cycle after the last one it finished
    last_step: int = -1
    moved_at: int | None = None
    reward: float = 0.0
    stats_window: tuple[float, int] = field(default_factory=lambda: (time.monotonic(), 0))


class AgentHost:
    """The hosted UAVs, driven by messages: the loop, inbox, beacons, liveliness and stats; the clock and the brain
    (made by `brain` from the host) are strategies."""

    def __init__(self, scenario: Scenario, transport: Transport, uavs: list[int],
                 checkpoints: dict[int, Path | None], brain: Callable[[AgentHost], Brain], stop: threading.Event,
                 log: logging.Logger, decision_delay_s: float = 0.0, run: str = "", carried: list[int] | None = None):
        self.scenario, self.stop, self.log = scenario, stop, log
        self.decision_delay_s = decision_delay_s
        self.n = n = scenario.world.n_uavs
        self.transport = transport
        limits, seed = Limits.of(scenario), scenario.run.seed
        inbox = Inbox()
        self.carried = carried or uavs       # the UAVs the process's keys name (its identity): a refused one too
        chunk = keys.chunk_of(self.carried)
        self.shared = Node(transport, run, "host", chunk, limits, inbox=inbox, owns_transport=False,
                           sender=keys.identity_of(self.carried))
        self.run_id = self.shared.run
        self.uavs = [Hosted(k, Node(transport, run, "agent", k, limits, scenario.link, make_rng(seed, "link", k),
                                    inbox=inbox, owns_transport=False), checkpoints.get(k)) for k in uavs]
        self.row_of = {k: i for i, k in enumerate(uavs)}
        self.sensors_key = keys.sensors(self.run_id, self.carried)
        self.bundle_keys: dict[type[Bundle], str] = {
            CommandBundle: keys.cmd(self.run_id, self.carried), BeaconBundle: keys.beacon(self.run_id, self.carried),
            LearningBundle: keys.learning(self.run_id, self.carried)}
        self.impaired = self.uavs[0].node.link is not None
        self.book = BeaconBook(len(uavs), n)
        self.alive = np.zeros(n + 1, dtype=bool)        # the agents' liveliness, by UAV id
        self.alive_version = 0
        self.own = np.zeros((len(uavs), n + 1), dtype=bool)
        self.own[np.arange(len(uavs)), uavs] = True
        self.policy_errors = np.zeros(len(uavs), dtype=np.int64)   # per row: decisions its policy failed
        self.done = False
        self.world_heard = time.monotonic()     # the last sensors or status from the world
        self.world_lost: str | None = None      # why the host gave up on its world
        self.brain = brain(self)
        self.clock = AGENT_CLOCKS[scenario.run.clock](self)
        self._foreign_checked = -FOREIGN_STATUS_CHECK_S
        self._last_stats = 0.0
        self.shared.watch_liveliness(keys.all_alive(self.run_id, "agent"), self._on_alive)
        # every beacon, its own UAVs' too (the reward leaves a UAV's own out)
        self.beacons = self.shared.subscribe(keys.all_uavs(self.run_id, "beacon"), BeaconBundle, structs=True)
        self.shared.subscribe(keys.world_status(self.run_id), Status)
        self.sensors = self.shared.subscribe(self.sensors_key, SensorsBundle, structs=True)
        self.shared.declare_token(keys.host_alive(self.run_id, self.carried))     # first: where sensors go
        for h in self.uavs:
            h.node.announce()

    @property
    def nodes(self) -> list[Node]:
        return [h.node for h in self.uavs] + [self.shared]

    def close(self) -> None:
        close_all(self.nodes, self.transport)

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
            self.brain.save(i)

    def _bell(self) -> Source:
        """What the host waits on: the peers' beacons while a cycle is open, else its sensors."""
        return self.beacons if self.clock.awaits_sensors() is None else self.sensors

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
        if item.key == self.sensors_key:             # sensors and beacons come as structs: told by their keys
            self.world_heard = time.monotonic()
            self._on_sensors(item)
        elif isinstance(msg, Status):
            if msg.fingerprint != self.scenario.fingerprint:
                self._foreign_status(item.key)
                return                      # never acted on, whatever world sent it
            self.world_heard = time.monotonic()
            if msg.state == "done" and not self.done:
                self.log.info("mission done at cycle %d", msg.step)
                self.done = True
        else:
            self._on_beacons(item)

    def _on_sensors(self, item: Received) -> None:
        """Each row to its hosted UAV, through that UAV's own link model (a row it delays comes back alone)."""
        for row in item.message.rows:
            i = self.row_of.get(row.uav)
            if i is None:                            # a UAV this process carries but left out
                continue
            if self.impaired and item.to is None and not self.uavs[i].node.passes(item, row, i):
                continue
            self.clock.on_sensors(i, row)

    def _on_beacons(self, item: Received) -> None:
        """Keep each row of a process's beacons once; each hosted UAV (not the row's) hears it through its own link
        model."""
        bundle = item.message
        step = bundle.step
        if item.to is not None:                     # a delayed beacon reaching one hosted UAV now
            self.book.hear(item.to, bundle.rows[0].uav, step)
            return
        for row in bundle.rows:
            self.book.keep(row.uav, row)
        if not self.impaired:
            self.book.hear(slice(None), [row.uav for row in bundle.rows], step)
            return
        for row in bundle.rows:
            k = row.uav
            for i, h in enumerate(self.uavs):
                if h.k != k and h.node.passes(item, row, i):
                    self.book.hear(i, k, step)

    def bundles(self, cls: type[Bundle], rows: Sequence[tuple[int, SensorStruct, Sequence[Any]]]
                ) -> list[tuple[Publisher, bytes]]:
        """This process's bundles of `cls` for `rows` ((hosted row, the sensor row it answers, its own values in
        their declared order)), one per step among them (usually one), rows in UAV order, for `put_all`."""
        by_step: dict[int, tuple[float, list[Any]]] = {}
        uavs, row = self.uavs, cls.row
        for i, m, values in sorted(rows, key=lambda entry: entry[0]):     # hosted rows are in UAV order
            by_step.setdefault(m.step, (m.sim_time, []))[1].append(row(uavs[i].k, values))
        key = self.bundle_keys[cls]
        return [self.shared.prepare_row(key, cls, step, sim_time, (out,)) for step, (sim_time, out) in by_step.items()]

    def sense(self, i: int, msg: SensorStruct) -> None:
        """Take in a sensor message the clock acts on: a move for a cycle already begun means the world went back
        (it was restarted); the test phase starts with the first test message."""
        h = self.uavs[i]
        if msg.phase == MOVE and msg.step <= h.last_step:
            self.brain.rewind(i, msg.step)
            h.last_step, h.moved_at = msg.step - 1, None
            self.book.forget(i)
        if msg.mode != h.mode:
            self.brain.enter_mode(i, msg.mode, msg.step)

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

    # -- the three steps of a cycle, for the hosted UAVs ready together: the brain's -----------------------
    def decide_move(self, batch: Batch) -> None:
        self.brain.decide_move(batch)

    def decide_align(self, batch: Batch) -> None:
        self.brain.decide_align(batch)

    def finish_cycle(self, batch: Batch, counted: np.ndarray) -> None:
        self.brain.finish_cycle(batch, counted)

    # -- stats ------------------------------------------------------------------------------------------
    def publish_final_stats(self) -> None:
        """Last NodeStats before closing, so the recorder can compare complete counts."""
        self._housekeeping(force=True)

    def _housekeeping(self, force: bool = False) -> None:
        """The process's NodeStats about once a second, with each hosted UAV's counters as a row."""
        now = time.monotonic()
        if not force and now - self._last_stats < STATS_INTERVAL_S:
            return
        self._last_stats = now
        rows, rates = [], []
        for i, h in enumerate(self.uavs):
            start, steps = h.stats_window
            step = max(h.last_step, 0)
            rates.append(max((step - steps) / max(now - start, 1e-9), 0.0))
            rows.append({"uav": h.k, "mode": h.mode, "cycles": h.cycles, "last_step": h.last_step,
                         "steps_per_s": rates[-1], "reward": float(h.reward),
                         "link_lost": h.node.link_lost, "policy_errors": int(self.policy_errors[i])})
            h.stats_window = (now, step)
        step = max(max(h.last_step for h in self.uavs), 0)
        mode = "test" if any(h.mode == "test" for h in self.uavs) else "train"
        self.shared.publish_stats(mode, step, step * self.scenario.world.step_s, max(rates),
                                  float(np.mean([h.reward for h in self.uavs])), int(self.policy_errors.sum()),
                                  sum(h.node.link_lost for h in self.uavs), rows)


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
    labels = load_labels(scenario) if policy is None else None   # bad input fails here, before the router is contacted
    resumes, refused = load_resumes(scenario, run, checkpoints, log) if policy is None else ({}, {})
    hosted = [k for k in uavs if k not in refused]
    if not hosted:
        raise CheckpointError("no UAV of this process can run: " + "; ".join(refused.values()))
    identity = keys.identity_of(uavs)
    config = load_config("client", connect=[connect], certs=certs, identity=identity)
    session = open_session(config, identity, stop)
    run_host(scenario, ZenohTransport(session), run, hosted, labels, checkpoints, resumes, stop, log, decision_delay_s,
             policy, carried=uavs)
    return ExitCode.BAD_INPUT if refused else ExitCode.OK


def run_host(scenario: Scenario, transport: Transport, run: str, uavs: list[int], labels: PolicyLabels | None,
             checkpoints: dict[int, Path | None], resumes: dict[int, Checkpoint], stop: threading.Event,
             log: logging.Logger, decision_delay_s: float = 0.0, policy: Policy | None = None,
             carried: list[int] | None = None) -> None:
    """The hosted UAVs on a transport (zenoh, or common.transport.MemoryTransport: no router): they join once the
    world's scenario is checked, run until the mission is done or they are stopped, then publish their final
    stats; the transport is closed at the end. With `policy` they fly it instead of the fuzzy learner (whose
    `labels` it then needs not). `carried`: the UAVs the process's identity names, if more than `uavs` (its keys
    name them all)."""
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
    brain: Callable[[AgentHost], Brain]
    if policy is not None:
        brain = lambda host: PolicyBrain(host, policy)     # noqa: E731
    elif labels is not None:
        brain = lambda host: FuzzyBrain(host, labels, resumes)     # noqa: E731
    else:
        raise PrlError("the fuzzy learner needs its labels")
    host = AgentHost(scenario, transport, uavs, checkpoints, brain, stop, log, decision_delay_s, run, carried)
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
