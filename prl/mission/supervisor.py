"""`prl up`: start the router, the world, one agent per UAV and the recorder as OS processes, watch and
restart them, show a live status table, and stop everything in order.

Each start of a process logs to its own file, {out}/logs/NAME.log, then NAME.restart1.log, ... Every
child gets SIGTERM when the supervisor dies, even by SIGKILL (prl.runtime.lifecycle.die_with_parent), so nothing
outlives it. Readiness comes from zenoh itself: the router is ready when the supervisor's session opens,
the recorder when its liveliness token appears. A crashed process is restarted with exponential backoff up
to `max_restarts` times (an agent resumes from its checkpoint); after that the supervisor stops everything
and exits 1. A process that exits 2 refused its configuration (another scenario, a checkpoint that does
not fit): it is not restarted and the mission stops with exit 2. Stopping signals the world (it finishes
its cycle and checkpoints), then the agents (they checkpoint the same cycle), each within `STOP_TIMEOUT_S`;
then the recorder, which may take as long as it keeps making progress (up to `--drain-limit`); a recorder
that has to be killed has its file recovered and its loss counted, and `prl up` exits 1. When the mission is
done it writes summary.json, the contract of `prl train`, with every UAV's final q-values gathered over zenoh
(from their Learning messages), whether the result is complete (every UAV there for every cycle, the
recording lacking nothing) and why not; an incomplete mission exits 3. An agent that lost its world (exit 5) is
not restarted: the mission ends here, incomplete (exit 3).

Its parts are listed in prl/mission/__init__.py; this module holds readiness, the mission's messages, the
recorder's drain and the outcome.
"""

from __future__ import annotations

import dataclasses
import os
import subprocess
import sys
import time
from importlib import resources
from pathlib import Path
from typing import Any

from rich.console import Console
from rich.live import Live
from rich.table import Table

from common import keys
from common.config import Scenario
from common.errors import ExitCode, PrlError, RuntimeFailure
from common.keys import uav_spec
from common.messages import Learning, LearningBundle, Limits, NodeStats, Status, row_message
from common.node import Node
from common.policy_spec import team_policies
from common.provenance import utc_stamp
from common.zenoh_config import load_config
from common.zenoh_session import ZenohTransport, open_session, try_open
from prl.mission import status, summary
from prl.mission.folder import recording_pattern
from prl.mission.options import UpOptions
from prl.mission.plan import agent_groups, endpoint_of, plan
from prl.recording import loss
from prl.runtime.launch import free_port
from prl.runtime.lifecycle import stop_on_signals
from prl.runtime.processes import Proc, ProcessManager

READY_TIMEOUT_S = 15.0
DRAIN_STALL_S = 10.0         # a stopping recorder that records nothing for this long is killed
DRAIN_REPORT_S = 2.0
FINAL_LEARNING_WAIT_S = 5.0  # after the mission: how long to wait for every UAV's last Learning message
PLAIN_STATUS_INTERVAL_S = 5.0


def process_name(role: str, ident: str) -> str:
    """The supervisor's name for a node: "world", "recorder", or "agent-K"."""
    return f"{role}-{ident}" if role == "agent" else role


def per_uav_stats(msg: NodeStats) -> dict[str, NodeStats]:
    """An agent process's NodeStats as one per UAV ("agent-K"), each with its row's counters; the process's
    message counts go on its first UAV's (the status view sums a process's UAVs)."""
    out = {}
    for i, row in enumerate(msg.uavs):
        first = i == 0
        out[f"agent-{row.uav}"] = dataclasses.replace(
            msg, role="agent", state=row.mode, step=max(row.last_step, 0), steps_per_s=row.steps_per_s,
            reward=row.reward, link_lost=row.link_lost, policy_errors=row.policy_errors, uavs=[],
            msgs_in=msg.msgs_in if first else 0, msgs_out=msg.msgs_out if first else 0,
            dropped=msg.dropped if first else 0)
    return out


class Supervisor:
    def __init__(self, scenario: Scenario, options: UpOptions):
        self.scenario, self.opt = scenario, options
        self.console = Console(stderr=True, soft_wrap=True)   # long paths and messages stay on one line
        self.stop_event = stop_on_signals()       # Ctrl-C / SIGTERM stop the mission in order
        self.procs: dict[str, Proc] = {}
        self.manager = ProcessManager(self.procs, options.max_restarts, self.console.print)
        self.members = status.Members({})
        self.stats: dict[str, NodeStats] = {}
        self.learning: dict[int, Any] = {}      # each UAV's latest Learning: (its bundle, its row), checked
        self.heard: dict[str, list[loss.Report]] = {}   # per sender: its last report of each start
        self.recording_lost: dict[str, int] | None = None          # counted once a recorder failed
        self.recording_unwritable = False                          # its disk was full: nothing to count on it
        self.started_at = time.time()
        self.summary: dict | None = None
        self.alive: set[str] = set()
        self.world_state = "starting"
        self.failed: str | None = None                 # the process that failed for good, and how
        self.failure = ExitCode.OK
        self.recording_damaged = False                 # a recorder failed or its file had to be recovered
        self.endpoint = endpoint_of(options, free_port())
        self.policies = team_policies(scenario.run.policies, scenario.world.n_uavs)   # each UAV's, by id

    # -- running ----------------------------------------------------------------------------------
    def run(self) -> ExitCode:
        if self.opt.certs is not None and self._missing_identities(self.opt.certs):
            self._make_certs()
        self.procs = plan(self.scenario, self.opt, self.endpoint)
        groups = self._groups()
        self.members = status.Members({name: [f"agent-{k}" for k in uavs] for name, uavs in groups.items()},
                                      {name: self.policies[uavs[0]] for name, uavs in groups.items()})
        self.manager = ProcessManager(self.procs, self.opt.max_restarts, self.console.print)
        how = "resuming" if self.opt.resumed else "fresh"
        per = self.opt.agents_per_process
        shape = f"{len(groups)} agent processes of up to {per} UAVs" if per > 1 else "one process per UAV"
        self.console.print(f"[bold]prl up[/bold]: run [cyan]{self.opt.run}[/cyan] ({how}), scenario "
                           f"{self.scenario.name} ({self.scenario.fingerprint}), clock {self.scenario.run.clock}, "
                           f"policies {self.scenario.run.policies}, "
                           f"{len(self.opt.agents)} agents here in {shape}, router {self.endpoint}, "
                           f"output {self.opt.out}")
        node = None
        try:
            node = self._connect()
            if node is None:
                return ExitCode.INTERRUPTED
            if "recorder" in self.procs:
                self.procs["recorder"].start()
                self._await_alive(self.procs["recorder"])
                if self.opt.foxglove_port is not None:
                    self.console.print(f"prl up: live view on ws://127.0.0.1:{self.opt.foxglove_port}")
            self.manager.start_pending()
            self._watch(node)
            if self._mission_complete():
                self._await_final_learning(node)
                self._write_summary([])          # before the recorder's drain, which may take long
            elif self.failed and self.failure == ExitCode.INCOMPLETE:      # an agent lost its world
                self._write_summary([f"{self.failed}: {self.procs[self.failed].last_line()}"])
        finally:
            self._shutdown(node)
        if self.summary is not None and "recorder" in self.procs:
            summary.add_recording(self.summary, self._recording_loss(), self.opt.out)
        outcome = self._outcome()
        self._report(outcome)
        return outcome

    def _connect(self) -> Node | None:
        """Start the router (if this mission has its own) and open the supervisor's session: the router is ready
        when that session opens. Subscribes to stats, status and learning, and watches liveliness."""
        config = load_config("client", connect=[self.endpoint], certs=self.opt.certs, identity="supervisor")
        router = self.procs.get("router")
        if router is None:
            session = open_session(config, "supervisor", self.stop_event)
        else:
            router.start()
            deadline = time.monotonic() + READY_TIMEOUT_S
            while (session := try_open(config)) is None:
                if router.poll() is not None:
                    raise RuntimeFailure(f"router exited with {router.poll()} at start:\n{router.tail()}")
                if time.monotonic() > deadline:
                    raise RuntimeFailure(f"router not ready after {READY_TIMEOUT_S:.0f} s:\n{router.tail()}")
                if self.stop_event.wait(0.1):
                    return None
        node = Node(ZenohTransport(session), self.opt.run, "supervisor", 0, Limits.of(self.scenario))
        node.subscribe(keys.all_stats(self.opt.run), NodeStats)
        node.subscribe(keys.world_status(self.opt.run), Status)
        node.subscribe(keys.all_uavs(self.opt.run, "learning"), LearningBundle, structs=True)   # read at the end only
        node.watch_liveliness(keys.all_alive(self.opt.run), self._on_alive)
        node.announce()
        return node

    def _await_alive(self, proc: Proc) -> None:
        """Wait for a node's liveliness token (its readiness), or fail naming what it said."""
        deadline = time.monotonic() + READY_TIMEOUT_S
        while proc.name not in self.alive and not self.stop_event.is_set():
            if (code := proc.poll()) is not None:
                failure = PrlError if code == ExitCode.BAD_INPUT else RuntimeFailure
                raise failure(f"{proc.name} exited with {code} at start: {proc.last_line()}")
            if time.monotonic() > deadline:
                raise RuntimeFailure(f"{proc.name} not alive after {READY_TIMEOUT_S:.0f} s:\n{proc.tail()}")
            time.sleep(0.05)

    def _missing_identities(self, certs: Path) -> list[str]:
        """This machine's nodes that have no certificate in the certificates folder yet."""
        names = ["supervisor", *(["router"] if not self.opt.connect else []), *(["recorder"] if self.opt.record else []),
                 *(["world"] if self.opt.start_world else []),
                 *self._groups()]
        return [n for n in names if not (certs / f"{n}.pem").is_file()]

    def _make_certs(self) -> None:
        """A CA and per-node certificates and passwords for this mission (deploy/zenoh/make_certs.sh); into a folder
        that has its CA, only the missing nodes'."""
        script = resources.files("common.zenoh_configs").joinpath("make_certs.sh")
        hosts = [name for name in self._groups() if name.startswith("host-")]
        lone = self.scenario.world.n_uavs if self.opt.agents_per_process == 1 else 0
        env = {**os.environ, "AGENTS": str(lone), "IDENTITIES": " ".join(hosts)}
        result = subprocess.run(["bash", str(script), str(self.opt.certs)], capture_output=True, text=True, env=env,
                                timeout=120)
        if result.returncode != 0:
            raise RuntimeFailure(f"make_certs.sh failed:\n{result.stderr[-2000:]}")
        self.console.print(f"prl up: made certificates and passwords in {self.opt.certs}")

    def mcap_files(self, since: float = 0.0) -> list[Path]:
        """This mission's recordings (RUN-UTCTIME*.mcap) in the order they were started, those written since the
        Unix time `since` (a restarted recorder starts a new one; a split one continues in parts)."""
        from prl.recording.reading import in_start_order

        return in_start_order([p for p in self.opt.recordings.glob(recording_pattern(self.opt.run))
                               if p.stat().st_mtime >= since])

    def _on_alive(self, key: str, alive: bool) -> None:
        parsed = keys.parse_alive(key)
        if parsed:
            (self.alive.add if alive else self.alive.discard)(process_name(parsed[1], parsed[2]))

    def _watch(self, node: Node) -> None:
        live = Live(self._table(), console=self.console, refresh_per_second=2, transient=False) \
            if self.console.is_terminal else None
        plain, last_plain = status.PlainStatus(), -PLAIN_STATUS_INTERVAL_S
        if live:
            live.start()
        try:
            while not self.stop_event.is_set():
                self._drain(node)
                failure = self.manager.check(self.world_state == "done")
                if failure is not None:
                    self.failed, self.failure = failure
                if self.failed or self._mission_complete():
                    break
                if live:
                    live.update(self._table())
                elif time.monotonic() - last_plain >= PLAIN_STATUS_INTERVAL_S:
                    last_plain = time.monotonic()
                    for line in plain.update(last_plain, self.world_state, self.procs, self.stats, self.alive,
                                             self.members, self._summary_uavs()):
                        print(line, file=sys.stderr, flush=True)
                self.stop_event.wait(0.2)
        finally:
            if live:
                live.update(self._table())
                live.stop()

    def _table(self) -> Table:
        return status.table(f"run {self.opt.run}: mission {self.world_state}", self.procs, self.stats, self.alive,
                                 self.members, self._summary_uavs())

    def _drain(self, node: Node) -> None:
        while (item := node.next(0.0)) is not None:
            msg = item.message
            if isinstance(msg, NodeStats):
                name = process_name(msg.role, msg.sender.rsplit("-", 1)[-1])
                previous = self.stats.get(name)
                if msg.state.startswith("write error") and (previous is None or previous.state != msg.state):
                    self.console.print(f"[red]prl up: {name}: {msg.state}; the recording stopped, the mission goes "
                                       f"on[/red]")
                if msg.role == "host":
                    self.stats.update(per_uav_stats(msg))
                else:
                    self.stats[name] = msg
                self._note_report(item.key, msg)
            elif isinstance(msg, Status):
                self.world_state = msg.state
            else:             # a LearningBundle, as the codec's checked struct: its rows are the UAVs' Learning
                for row in msg.rows:
                    self.learning[row.uav] = (msg, row)

    def _mission_complete(self) -> bool:
        """Where the world runs: it finished the mission. Elsewhere: every agent of this machine finished (they
        stop when the world says the mission is done; the summary then checks their q-values are final)."""
        world = self.procs.get("world")
        if world is not None:
            return world.poll() in (ExitCode.OK, ExitCode.INCOMPLETE) and self.world_state == "done"
        agents = self.manager.agents()
        return bool(agents) and all(p.state == "finished" for p in agents)

    def _groups(self) -> dict[str, list[int]]:
        """The agent processes of this machine and their UAVs (a process hosts UAVs of one policy)."""
        return agent_groups(self.opt.agents, self.opt.agents_per_process, self.policies)

    def _learners(self) -> list[int]:
        """The UAVs of the summary that fly the fuzzy learner: only they publish Learning (their q-values)."""
        return [k for k in self._summary_uavs() if self.policies[k] == "fuzzy"]

    def _final(self, k: int) -> bool:
        """Whether UAV k's last Learning message carries its final q-values (end of training, or the test)."""
        got = self.learning.get(k)
        return got is not None and (got[1].mode == "test" or got[1].step >= self.scenario.run.train_steps - 1)

    def _await_final_learning(self, node: Node) -> None:
        deadline = time.monotonic() + FINAL_LEARNING_WAIT_S
        while time.monotonic() < deadline and not all(self._final(k) for k in self._learners()):
            self._drain(node)
            time.sleep(0.05)

    def _summary_uavs(self) -> list[int]:
        """The UAVs this supervisor's summary covers: the whole team where the world runs, else its own agents."""
        return list(range(1, self.scenario.world.n_uavs + 1)) if self.opt.start_world else self.opt.agents

    # -- stopping ---------------------------------------------------------------------------------
    def _shutdown(self, node: Node | None) -> None:
        """The world (it finishes its cycle and checkpoints before the next one), then the agents (signalled at
        once, then waited for; they checkpoint the same cycle), then the recorder for as long as it makes
        progress, then the router."""
        self.manager.stop(["world"])
        self.manager.stop([p.name for p in self.manager.agents()])
        recorder = self.procs.get("recorder")
        if recorder is not None:
            self._stop_recorder(recorder, node)
        if node is not None:
            node.close()
        self.manager.stop(["router"])

    def _stop_recorder(self, proc: Proc, node: Node | None) -> None:
        """Let a stopping recorder write what it still holds while it makes progress (its stats count what it
        recorded), up to the drain limit; kill it only when it stalls or runs out of time. A recording that
        ends damaged or short is recovered where it can be and its loss counted (exit status 1)."""
        if not proc.interrupt():
            proc.wait_or_kill(0)
            if proc.state in ("backoff", "failed"):     # it crashed: its last file may be damaged
                self._recover_and_report()
            return
        start = last_progress = last_report = time.monotonic()
        recorded = -1
        while proc.poll() is None:
            now = time.monotonic()
            if node is not None:
                self._drain(node)
            stats = self.stats.get("recorder")
            if stats is not None and stats.msgs_in > recorded:
                recorded, last_progress = stats.msgs_in, now
            if now - last_progress > DRAIN_STALL_S or now - start > self.opt.drain_limit_s + DRAIN_STALL_S:
                break
            if now - last_report >= DRAIN_REPORT_S:
                last_report = now
                self.console.print(f"prl up: recorder finishing its file: {max(recorded, 0)} messages recorded, "
                                   f"{now - start:.0f} s (limit {self.opt.drain_limit_s:.0f} s)")
            time.sleep(0.1)
        code = proc.poll()
        result = proc.wait_or_kill(0)
        if code == 0:
            return
        if code is None:
            self.console.print(f"[red]prl up: recorder: {result}: it recorded nothing for "
                               f"{time.monotonic() - last_progress:.0f} s[/red]")
        elif code == ExitCode.WRITE_FAILED:
            self.recording_damaged = self.recording_unwritable = True
            self.console.print(f"[red]prl up: the recording is incomplete: {proc.last_line()}[/red]")
            return      # its disk is full: recover it elsewhere, as the recorder's error says
        elif code == ExitCode.INCOMPLETE:
            self.console.print(f"[red]prl up: the recorder stopped at its drain limit "
                               f"({self.opt.drain_limit_s:.0f} s) before writing everything[/red]")
        else:
            self.console.print(f"[red]prl up: recorder exited with {code}[/red]: {proc.last_line()}")
        self._recover_and_report()

    def _recover_and_report(self) -> None:
        """Recover this session's damaged recordings and report what the whole recording lost (exit status 1)."""
        self.recording_damaged = True
        self.recording_lost = self._exact_loss()

    def _note_report(self, key: str, msg: NodeStats) -> None:
        """Keep each sender's last report of each of its starts (a start begins where its seq goes back)."""
        report = loss.report_of(key, msg.seq, msg.wall_time, msg.sent)
        starts = self.heard.setdefault(msg.sender, [])
        if starts and msg.seq > starts[-1][1]:
            starts[-1] = report
        else:
            starts.append(report)

    def _recording_loss(self) -> dict[str, int] | None:
        """Per channel, what the recording lacks (None: it cannot be counted, its recorder could not write). A
        mission with one recorder start, no restart and finished files is counted from the recorders' own counts
        (metadata only); any other, from every message of every file (damaged ones recovered first) against every
        report of every start of each publisher."""
        if self.recording_unwritable:
            return None
        if self.recording_lost is not None:
            return self.recording_lost
        if not any(p.starts > 1 for p in self.procs.values()):
            missing = loss.channel_gaps(self.mcap_files(since=self.started_at))
            if missing is not None:
                return missing
        return self._exact_loss()

    def _exact_loss(self) -> dict[str, int]:
        readable = loss.recover_damaged(self.mcap_files(since=self.started_at), self.console)
        lost = loss.exact_loss(readable, self.opt.run, self.heard)
        loss.print_loss(lost, self.console)
        return lost

    # -- the outcome --------------------------------------------------------------------------------
    def _outcome(self) -> ExitCode:
        """The mission's exit status, decided here only: a process that failed for good says how (it refused its
        configuration, lost its world, or kept crashing), else a damaged recording fails the mission, else an
        incomplete summary makes it incomplete."""
        if self.failed:
            return self.failure
        if self.recording_damaged:
            return ExitCode.FAILED
        if self.summary is not None and not self.summary["complete"]:
            return ExitCode.INCOMPLETE
        return ExitCode.OK

    def _report(self, outcome: ExitCode) -> None:
        if self.failed:
            proc = self.procs[self.failed]
            if outcome == ExitCode.INCOMPLETE:
                self.console.print(f"[red]prl up: {self.failed} heard nothing from its world, so the mission ended "
                                   f"here INCOMPLETE (exit {outcome.value})[/red]: {proc.last_line()}")
                if self.summary is not None:
                    self._print_summary()
            elif outcome == ExitCode.BAD_INPUT:
                self.console.print(f"[red]prl up: {self.failed} refused to run (exit {outcome.value}), so the mission "
                                   f"stopped[/red]: {proc.last_line()}")
            else:
                self.console.print(f"[red]prl up: {self.failed} failed permanently[/red]; its log ({proc.log_path}) "
                                   f"ends with:\n{proc.tail()}")
        elif self.summary is not None:
            self._print_summary()
        else:
            self.console.print("prl up: stopped before the mission finished")

    def _write_summary(self, incomplete: list[str]) -> None:
        uavs = self._learners()
        missing = [k for k in uavs if not self._final(k)]
        if missing:
            self.console.print(f"[red]prl up: no final q-values from UAVs {missing}: the summary leaves them out[/red]")
            incomplete = [*incomplete, f"no final q-values from UAVs {uav_spec(missing)}"]
        limits = Limits.of(self.scenario)
        finals = {k: row_message(Learning, self.learning[k][0], self.learning[k][1], limits) for k in uavs
                  if k not in missing}
        team = self._summary_uavs()
        errors = {k: self.stats[f"agent-{k}"].policy_errors for k in team if f"agent-{k}" in self.stats}
        self.summary = summary.write(self.scenario, self.opt.run, self.opt.out, finals, self.opt.start_world,
                                     incomplete, {k: self.policies[k] for k in team}, errors, self.opt.deployment)

    def _print_summary(self) -> None:
        assert self.summary is not None           # printed once written
        summary.show(self.summary, self.opt.out, self.opt.start_world, self.mcap_files())


def default_run_id(scenario: Scenario) -> str:
    return f"{scenario.name}-{utc_stamp()}"
