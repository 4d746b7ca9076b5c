"""The world node (`prl world`): the simulator as a process — physics, targets and every UAV's sensors.

Publishes:  prl/{run}/uav/{uavs}/sensors (SensorsBundle: per agent process, a row per live UAV it carries; per
            phase in lockstep, per tick in async), prl/{run}/world/state (WorldState, every cycle),
            prl/{run}/world/status (Status), prl/{run}/stats/world/0 (NodeStats, about once a second)
Subscribes: prl/{run}/uav/*/cmd (CommandBundle), liveliness prl/{run}/alive/agent/* (which UAVs are live) and
            prl/{run}/alive/host/* (which agent process carries which UAVs: where their sensors go)
Queryable:  prl/{run}/world/info (the scenario as JSON with its fingerprint and resolved TOML, for agents and
            recorders to check they run the same scenario, and for late joiners)
Liveliness: prl/{run}/alive/world/0

One event loop (`WorldNode.run_cycle`) reads the inbox; the clock is a strategy (world/clocks.py). Clock
`lockstep`: each phase waits for every live agent's command (silent ones are held still after
`run.lockstep_timeout_s`); deterministic and equal to the in-process runner. Clock `async`: the world
ticks every step_s / time_scale wall seconds and applies the latest command of each UAV.
"""

from __future__ import annotations

import json
import logging
import os
import threading
import time
from pathlib import Path

import numpy as np

from common import keys, provenance
from common.config import Scenario, scenario_problems
from common.errors import DISK_FULL, CheckpointError, ExitCode
from common.exact_sum import ExactSum, exact_mean
from common.inbox import Received
from common.keys import uav_spec
from common.messages import CommandBundle, Limits, SensorsBundle, Status, WorldState, encoded_once
from common.node import Node, put_all
from common.rng import make_rng
from common.transport import Transport
from common.zenoh_config import load_config
from common.zenoh_session import ZenohTransport, open_session
from world.attendance import Attendance
from world.clocks import WORLD_CLOCKS
from world.dynamics import World
from world.sensors import ground_truth, listings

STATS_INTERVAL_S = 1.0
STATUS_INTERVAL_S = 1.0


class WorldNode:
    """Runs the mission: train_steps cycles of training, then test_steps greedy cycles on a fresh world."""

    def __init__(self, scenario: Scenario, node: Node, stop: threading.Event, log: logging.Logger, out: Path | None,
                 checkpoint: Path | None = None, resume: dict | None = None):
        self.scenario, self.node, self.stop, self.log, self.out = scenario, node, stop, log, out
        self.checkpoint_path = checkpoint
        self.first_step = 0
        self.n = scenario.world.n_uavs
        self.live: set[int] = set()   # the UAVs whose agent is alive and whose process is known: they are sent to
        self.live_version = 0         # counts liveliness changes (the lockstep clock's cue to look again)
        self.tokens: set[int] = set()         # the UAVs whose own liveliness token is there
        self.host_of: dict[int, str] = {}     # UAV -> the key chunk of the agent process carrying it (its token)
        self.attendance = Attendance(self.n)
        self.started = False          # the mission began: from now on a lost agent is a loss
        self.world = self._new_world("world")
        self.mode = "train"
        self.aims = np.full(self.n, -1, dtype=np.int64)
        self.clock = WORLD_CLOCKS[scenario.run.clock](self)
        self.reward_sums = {"train": ExactSum(), "test": ExactSum()}   # every UAV-cycle reward, exactly
        self.reward_counts = {"train": 0, "test": 0}
        self._last_stats = self._last_status = 0.0
        self._stats_window = (time.monotonic(), 0)
        self.step = 0
        self.start_time = time.time()
        self.mission_start = time.monotonic()      # set again when the mission's first cycle begins
        if resume is not None:
            self._resume(resume)
        node.watch_liveliness(keys.all_alive(node.run, "host"), self._on_host)
        node.watch_liveliness(keys.all_alive(node.run, "agent"), self._on_alive)
        node.subscribe(keys.all_uavs(node.run, "cmd"), CommandBundle, structs=True)
        node.declare_queryable(keys.world_info(node.run), self._info)
        node.announce()

    def save(self, next_step: int) -> None:
        """Checkpoint the world between cycles (before cycle `next_step`): state, generator, mode and reward sums
        (atomic write)."""
        s, w = self.world.state, self.world
        data = {"next_step": next_step, "mode": self.mode, "start_time": self.start_time,
                "uav_pos": s.uav_pos.tolist(), "target_pos": s.target_pos.tolist(),
                "target_heading": s.target_heading.tolist(), "episode": s.episode.tolist(), "world_step": s.step,
                "rng": w.rngs[0].bit_generator.state, "run": self.node.run, "fingerprint": self.scenario.fingerprint,
                "scenario_toml": self.scenario.canonical_toml(),
                "reward_partials": {m: e.partials for m, e in self.reward_sums.items()},
                "reward_counts": self.reward_counts, "attendance": self.attendance.state()}
        path = self.checkpoint_path
        assert path is not None                 # called only for a world that keeps a checkpoint
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(".tmp")
        try:
            tmp.write_text(json.dumps(data))
            os.replace(tmp, path)
        except OSError as exc:
            if exc.errno not in DISK_FULL:
                raise
            self.log.error("cannot save %s (%s); the mission goes on, the last saved checkpoint stays",
                           path, exc.strerror)

    def _resume(self, data: dict) -> None:
        self.mode = data["mode"]
        if self.mode == "test":
            self.world = self._new_world("test-world")
        s = self.world.state
        s.uav_pos[:] = data["uav_pos"]
        s.target_pos[:] = data["target_pos"]
        s.target_heading[:] = data["target_heading"]
        s.episode[:] = data["episode"]
        s.step = data["world_step"]
        self.world.rngs[0].bit_generator.state = data["rng"]
        self.reward_sums = {m: ExactSum(p) for m, p in data["reward_partials"].items()}
        self.reward_counts = data["reward_counts"]
        self.attendance.restore(data["attendance"])
        self.first_step, self.start_time = data["next_step"], data["start_time"]
        self.step = max(self.first_step - 1, 0)     # the last cycle run
        self.log.info("resumed from %s at cycle %d", self.checkpoint_path, self.first_step)

    def _new_world(self, role: str) -> World:
        return World(self.scenario.world, self.scenario.model.move_step, [make_rng(self.scenario.run.seed, role)])

    def _info(self) -> bytes:
        s = self.scenario
        return json.dumps({"scenario": s.name, "source": s.source, "text": s.text, "resolved": s.resolved_toml(),
                           "fingerprint": s.fingerprint, "canonical": s.canonical_toml(), "seed": s.run.seed,
                           "clock": s.run.clock, "start_time": self.start_time,
                           "pid": os.getpid(), **provenance.machine()}).encode()

    def _on_host(self, key: str, alive: bool) -> None:
        """An agent process came or went: its UAVs' sensors go to its key from the next phase on (the newest
        process carrying a UAV has it)."""
        uavs = keys.alive_host(key, self.n)
        if uavs is None:
            return
        chunk = keys.chunk_of(uavs)
        if alive:
            self.log.info("agent process %s is alive", keys.identity_of(list(uavs)))
            self.host_of.update(dict.fromkeys(uavs, chunk))
        else:
            for k in uavs:
                if self.host_of.get(k) == chunk:
                    del self.host_of[k]
        for k in uavs:
            self._look_again(k)

    def _on_alive(self, key: str, alive: bool) -> None:
        k = keys.alive_uav(key, self.n)
        if k is None:
            return
        if alive:
            self.tokens.add(k)
        else:
            self.tokens.discard(k)
        self._look_again(k)

    def _look_again(self, k: int) -> None:
        """UAV k is live while its token is there and its process is known (the world could not send it its
        sensors otherwise); the two tokens come in either order, a restarted world's in any."""
        alive = k in self.tokens and k in self.host_of
        if alive and k not in self.live:
            self.log.info("agent %d is alive", k)
            self.live.add(k)
            if self.started:
                self.attendance.back(k, self.step)
        elif not alive and k in self.live:
            self.log.warning("agent %d lost (liveliness token gone) at cycle %d", k, self.step)
            self.live.discard(k)
            if self.started:
                self.attendance.lost(k, self.step)
        else:
            return
        self.live_version += 1

    # -- the mission --------------------------------------------------------------------------------
    def run(self) -> bool:
        """Run to the end of the test phase; False if stopped early."""
        r = self.scenario.run
        if not self._wait_for_agents():
            return False
        total = r.train_steps + r.test_steps
        self.mission_start = time.monotonic()
        for t in range(self.first_step, total):
            if self.stop.is_set():
                if self.checkpoint_path is not None and t > self.first_step:
                    self.save(t)   # where a resumed mission carries on
                return False
            if t == r.train_steps:
                self.world, self.mode = self._new_world("test-world"), "test"
                self.aims[:] = -1
            self.step = t
            if r.clock == "lockstep":
                self._await_rejoin(t)
            self.run_cycle(t)
            self._housekeeping("running")
            if self.checkpoint_path is not None and (t + 1) % r.checkpoint_every == 0:
                self.save(t + 1)
        self._publish_status("done")
        self._write_result()
        return True

    def _wait_for_agents(self) -> bool:
        deadline = time.monotonic() + self.scenario.run.start_timeout_s
        while len(self.live) < self.n and time.monotonic() < deadline:
            if self.stop.wait(0.05):
                return False
            self._housekeeping("waiting")
        if len(self.live) < self.n:
            missing = sorted(set(range(1, self.n + 1)) - self.live)
            self.log.warning("starting without agents %s (not alive after %.0f s)", missing,
                             self.scenario.run.start_timeout_s)
        self.started = True
        for k in sorted(set(range(1, self.n + 1)) - self.live):
            self.attendance.lost(k, self.first_step, mid_mission=False)
        self._publish_status("running")
        return True

    def _await_rejoin(self, t: int) -> None:
        """Before lockstep cycle t: wait up to `run.rejoin_wait_s` for the agents lost mid-mission to come back
        (a partition heals, a crashed agent is restarted), so a short loss costs the cycles in flight, not a
        mission run on without them."""
        wait = self.scenario.run.rejoin_wait_s
        pending = self.attendance.lost_within(wait)
        if not pending:
            return
        self.log.warning("cycle %d: waiting up to %g s for lost agents %s to rejoin", t, wait, uav_spec(pending))
        while pending and not self.stop.is_set():
            self.node.pump(0.05, self._on_command)       # commands of earlier cycles: the clock ignores them
            self._housekeeping("running")
            pending = self.attendance.lost_within(wait)
        back = sorted(self.live & set(range(1, self.n + 1)))
        self.log.info("cycle %d: going on with agents %s", t, uav_spec(back) if back else "none")

    def run_cycle(self, t: int) -> None:
        """Cycle t: the one event loop. The clock begins the cycle; the inbox is read here and only here, each
        command handed to the clock, until the clock says the cycle is over."""
        self.clock.begin(t)
        while not self.clock.finished():
            self.node.pump(self.clock.wait_s(), self._on_command)

    def _on_command(self, item: Received) -> None:
        """A process's commands, each row its UAV's, through the world's link (a row it delays comes back alone)."""
        bundle = item.message
        for row in self.node.through_link(item):
            self.clock.on_command(row.uav, bundle.step, row)

    # -- publishing -----------------------------------------------------------------------------
    def _sim_time(self, t: int) -> float:
        return t * self.scenario.world.step_s

    def publish_sensors(self, t: int, phase: str, team: set[int]) -> None:
        """The sensors of this phase: the listings of every UAV made in one pass, then one bundle per agent
        process with a row for each of its UAVs that is live, put back to back."""
        absent = encoded_once([k - 1 for k in range(1, self.n + 1) if k not in team])   # the same in every row
        rows: dict[str, list] = {}
        host_of, live, mode, row = self.host_of, self.live, self.mode, SensorsBundle.row
        for k, listed in enumerate(listings(self.world), 1):
            # a live UAV's process is known (`_look_again`), but the liveliness callbacks run on zenoh's threads: a
            # process that just went may be gone from host_of before its UAVs leave `live` (a killed router once
            # crashed the world here); its UAVs get no sensors, as they will not once they are marked lost
            chunk = host_of.get(k) if k in live else None
            if chunk is not None:
                rows.setdefault(chunk, []).append(row(k, (phase, mode, *listed, absent)))
        sim_time, run, now = self._sim_time(t), self.node.run, time.time()
        put_all([self.node.prepare_row(keys.key("sensors", run, uavs=chunk), SensorsBundle, t, sim_time, (bundle,),
                                       now) for chunk, bundle in rows.items()])

    def publish_state(self, t: int) -> None:
        tracked, rewards = ground_truth(self.world, self.scenario, self.aims[None])
        pairs = np.divmod(np.flatnonzero(tracked[0]), tracked.shape[2])   # (UAV, target) order, faster than np.nonzero
        s = self.world.state
        self.reward_sums[self.mode].add(rewards[0].tolist())
        self.reward_counts[self.mode] += self.n
        live = np.array([k in self.live for k in range(1, self.n + 1)])
        self.node.publish(keys.world_state(self.node.run), WorldState, t, self._sim_time(t), mode=self.mode,
                          episode=int(s.episode[0]), uav_pos=s.uav_pos[0], target_pos=s.target_pos[0],
                          target_values=self.world.target_values, aims=self.aims.copy(),
                          tracked_uavs=pairs[0], tracked_targets=pairs[1],
                          rewards=rewards[0], live=live)

    def _publish_status(self, state: str) -> None:
        r = self.scenario.run
        self.node.publish(keys.world_status(self.node.run), Status, self.step, self._sim_time(self.step),
                          state=state, clock=r.clock, train_steps=r.train_steps, test_steps=r.test_steps,
                          start_time=self.start_time, step_s=self.scenario.world.step_s,
                          fingerprint=self.scenario.fingerprint)
        self._last_status = time.monotonic()

    def _housekeeping(self, state: str) -> None:
        now = time.monotonic()
        if now - self._last_status >= STATUS_INTERVAL_S:
            self._publish_status(state)
        if now - self._last_stats >= STATS_INTERVAL_S:
            start, steps = self._stats_window
            rate = (self.step - steps) / max(now - start, 1e-9)
            self._stats_window = (now, self.step)
            mode = self.mode
            reward = self.reward_sums[mode].total / max(self.reward_counts[mode], 1)
            self.node.publish_stats(state, self.step, self._sim_time(self.step), rate, reward)
            self._last_stats = now

    def publish_final_stats(self) -> None:
        """Last NodeStats before closing, so the recorder can compare complete counts."""
        self._last_stats = 0.0
        self._housekeeping("stopped")

    def complete(self) -> bool:
        """The mission ran to its end with its whole team (world/attendance.py says when that is)."""
        return self.attendance.complete(self.scenario.run.clock == "lockstep")

    def _write_result(self) -> None:
        if self.out is None:
            return
        self.out.mkdir(parents=True, exist_ok=True)
        avg = {m: exact_mean(self.reward_sums[m].partials, self.reward_counts[m]) for m in self.reward_sums}
        result = {"avg_reward_train": avg["train"], "avg_reward_test": avg["test"], "steps": self.step + 1,
                  "reward_cycles": {m: c // self.n for m, c in self.reward_counts.items()},
                  "mission_wall_s": time.monotonic() - self.mission_start, "machine": provenance.machine(),
                  "complete": self.complete(), "uavs": self.attendance.report(), **self.clock.result()}
        (self.out / "world-result.json").write_text(json.dumps(result) + "\n")


WORLD_CHECKPOINT_FIELDS = ("next_step", "mode", "start_time", "uav_pos", "target_pos", "target_heading", "episode",
                           "world_step", "rng", "run", "fingerprint", "scenario_toml", "reward_partials",
                           "reward_counts", "attendance")


def read_world_checkpoint(path: Path, scenario: Scenario, run: str) -> dict:
    """The world checkpoint of this run and scenario, or CheckpointError naming the file and what is wrong."""
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise CheckpointError(f"{path}: cannot read world checkpoint: {exc}") from None
    missing = [f for f in WORLD_CHECKPOINT_FIELDS if not isinstance(data, dict) or f not in data]
    if missing:
        raise CheckpointError(f"{path}: not a world checkpoint (missing {', '.join(missing)})")
    unknown = sorted(set(data) - set(WORLD_CHECKPOINT_FIELDS))
    if unknown:
        raise CheckpointError(f"{path}: unknown world checkpoint field {', '.join(map(repr, unknown))}")
    problems = [f"run {run!r} here, {data['run']!r} in the checkpoint"] if data["run"] != run else []
    problems += [f"scenario {d}" for d in scenario_problems(scenario, str(data["fingerprint"]),
                                                            str(data["scenario_toml"]), "the checkpoint")]
    if problems:
        raise CheckpointError(f"{path.name}: does not fit this mission: " + "; ".join(problems) + f" ({path})")
    return data


def main(scenario: Scenario, run: str, connect: str, out: Path | None, stop: threading.Event, log: logging.Logger,
         checkpoint: Path | None = None, certs: Path | None = None) -> int:
    """Open the session, run the mission, close everything: 0 when the mission completed with its whole team or
    was stopped, 3 (ExitCode.INCOMPLETE) when it ran to its end without part of its team (world-result.json says who
    and for how long)."""
    # a bad checkpoint fails here, before the router is contacted
    resume = read_world_checkpoint(checkpoint, scenario, run) if checkpoint is not None and checkpoint.is_file() \
        else None
    session = open_session(load_config("client", connect=[connect], certs=certs, identity="world"), "world", stop)
    with world_node(ZenohTransport(session), scenario, run) as node:
        outcome = run_world(scenario, node, stop, log, out, checkpoint, resume)
    return ExitCode.INCOMPLETE if outcome == "incomplete" else ExitCode.OK


def world_node(transport: Transport, scenario: Scenario, run: str) -> Node:
    """The world's node on any Transport (zenoh's, or common.transport.MemoryTransport: no router)."""
    return Node(transport, run, "world", 0, Limits.of(scenario), scenario.link, make_rng(scenario.run.seed, "link", 0))


def run_world(scenario: Scenario, node: Node, stop: threading.Event, log: logging.Logger, out: Path | None,
              checkpoint: Path | None = None, resume: dict | None = None) -> str:
    """The world on an open node, then its final stats: "complete" (the whole mission with its whole team),
    "incomplete" (to its end, part of the team missing for some cycles) or "stopped" (before its end)."""
    world = WorldNode(scenario, node, stop, log, out, checkpoint, resume)
    try:
        if not world.run():
            return "stopped"
        if world.complete():
            return "complete"
        log.warning("mission done but incomplete: %s", world.attendance.summary_line())
        return "incomplete"
    finally:
        world.publish_final_stats()
