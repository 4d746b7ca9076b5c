"""`prl up`: start the router, the world, one agent per UAV and the recorder as OS processes, watch and
restart them, show a live status table, and stop everything in order.

Each start of a process logs to its own file, {out}/logs/NAME.log, then NAME.restart1.log, ... Every
child gets SIGTERM when the supervisor dies, even by SIGKILL (prl.lifecycle.die_with_parent), so nothing
outlives it. Readiness comes from zenoh itself: the router is ready when the supervisor's session opens,
the recorder when its liveliness token appears. A crashed process is restarted with exponential backoff up
to `max_restarts` times (an agent resumes from its checkpoint); after that the supervisor stops everything
and exits 1. A process that exits 2 refused its configuration (another scenario, a checkpoint that does
not fit): it is not restarted and the mission stops with exit 2. Stopping signals the world (it finishes
its cycle and checkpoints), then the agents (they checkpoint the same cycle), each within `STOP_TIMEOUT_S`;
then the recorder, which may take as long as it keeps making
progress (up to `--drain-limit`); a recorder that has to be killed has its file recovered and its loss
counted, and `prl up` exits 1. When the mission is done it writes summary.json, the contract of
`prl train`, with every UAV's final q-values gathered over zenoh (from their Learning messages).
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from datetime import datetime, timezone
from importlib import resources
from pathlib import Path

from rich.console import Console
from rich.live import Live
from rich.table import Table

from common import keys
from common.bus import Node, load_config, open_session, try_open
from common.config import Scenario
from common.errors import EXIT_BAD_INPUT, PrlError, RuntimeFailure
from common.messages import Learning, Limits, NodeStats, Status
from prl.lifecycle import DRAIN_LIMIT_S, EXIT_RECORDING_INCOMPLETE, EXIT_WRITE_FAILED, MAX_RESTARTS
from prl.procs import Proc
from prl.train import summary_dict

BACKOFF_START_S = 0.5
STOP_TIMEOUT_S = 5.0
READY_TIMEOUT_S = 15.0
DRAIN_STALL_S = 10.0         # a stopping recorder that records nothing for this long is killed
DRAIN_REPORT_S = 2.0
FINAL_LEARNING_WAIT_S = 5.0  # after the mission: how long to wait for every UAV's last Learning message
PLAIN_STATUS_INTERVAL_S = 5.0
SUMMARY_UAVS_SHOWN = 10


def process_name(role: str, ident: str) -> str:
    """The supervisor's name for a node: "world", "recorder", or "agent-K"."""
    return f"{role}-{ident}" if role == "agent" else role


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@dataclass
class UpOptions:
    scenario_spec: str | None
    cli_overrides: list[str]
    out: Path
    run: str
    listen: str | None
    connect: str | None
    agents: list[int]
    start_world: bool
    link: list[str] = field(default_factory=list)
    max_restarts: int = MAX_RESTARTS
    record: bool = True
    foxglove_port: int | None = None
    certs: Path | None = None
    drain_limit_s: float = DRAIN_LIMIT_S
    resumed: bool = False
    record_to: Path | None = None          # where the recorder writes (default: out)
    split_args: list[str] = field(default_factory=list)   # --split-size / --split-duration for the recorder

    @property
    def recordings(self) -> Path:
        return self.record_to or self.out


class Supervisor:
    def __init__(self, scenario: Scenario, options: UpOptions):
        self.scenario, self.opt = scenario, options
        self.console = Console(stderr=True, soft_wrap=True)   # long paths and messages stay on one line
        self.stop_event = threading.Event()
        self.procs: dict[str, Proc] = {}
        self.stats: dict[str, NodeStats] = {}
        self.learning: dict[int, Learning] = {}    # each UAV's latest Learning: its q-values, wherever it runs
        self.earlier_sent: dict[str, list[dict[str, int]]] = {}   # per process: `sent` of its earlier starts
        self.started_at = time.time()
        self.summary: dict | None = None
        self.alive: set[str] = set()
        self.world_state = "starting"
        self.failed: str | None = None
        self.exit_code = 0
        scheme = "tls" if options.certs is not None else "tcp"
        self.endpoint = options.connect or options.listen or f"{scheme}/127.0.0.1:{free_port()}"

    # -- building the processes -----------------------------------------------------------------
    def _cli(self, *args: str) -> list[str]:
        return [sys.executable, "-m", "prl.cli", *args]

    def _scenario_argv(self) -> list[str]:
        argv = [self.opt.scenario_spec] if self.opt.scenario_spec else []
        for o in self.opt.cli_overrides:
            argv += ["--set", o]
        return argv

    def _plan(self) -> None:
        logs, run, out = self.opt.out / "logs", self.opt.run, self.opt.out
        secure = ["--secure", str(self.opt.certs)] if self.opt.certs is not None else []
        common = [*self._scenario_argv(), "--run", run, "--connect", self.endpoint, *secure]
        if not self.opt.connect:
            links = [arg for ep in self.opt.link for arg in ("--connect", ep)]
            self.procs["router"] = Proc("router", self._cli("router", "--listen", self.endpoint, *links, *secure), logs)
        if self.opt.record:
            live = ["--foxglove", str(self.opt.foxglove_port)] if self.opt.foxglove_port is not None else []
            self.procs["recorder"] = Proc("recorder", self._cli(
                "record", *common, "--out", str(self.opt.recordings), "--drain-limit", str(self.opt.drain_limit_s),
                *self.opt.split_args, *live), logs)
        if self.opt.start_world:
            self.procs["world"] = Proc("world", self._cli("world", *common, "--out", str(out), "--checkpoint",
                                                          str(out / "checkpoints" / "world.ckpt.json")), logs)
        for k in self.opt.agents:
            ckpt = out / "checkpoints" / f"uav-{k}.ckpt.json"
            self.procs[f"agent-{k}"] = Proc(f"agent-{k}", self._cli(
                "agent", *common, "--uav", str(k), "--checkpoint", str(ckpt)), logs)

    # -- running ----------------------------------------------------------------------------------
    def run(self) -> int:
        if self.opt.certs is not None and not (self.opt.certs / "ca.pem").is_file():
            self._make_certs()
        self._plan()
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, lambda *_: self.stop_event.set())
        how = "resuming" if self.opt.resumed else "fresh"
        self.console.print(f"[bold]prl up[/bold]: run [cyan]{self.opt.run}[/cyan] ({how}), scenario "
                           f"{self.scenario.name} ({self.scenario.fingerprint}), clock {self.scenario.run.clock}, "
                           f"router {self.endpoint}, output {self.opt.out}")
        node = None
        try:
            node = self._connect()
            if node is None:
                return 130
            if "recorder" in self.procs:
                self.procs["recorder"].start()
                self._await_alive(self.procs["recorder"])
                if self.opt.foxglove_port is not None:
                    self.console.print(f"prl up: live view on ws://127.0.0.1:{self.opt.foxglove_port}")
            for proc in self.procs.values():
                if proc.state == "pending":
                    proc.start()
            self._watch(node)
            if self._mission_complete():
                self._await_final_learning(node)
                self._write_summary()          # before the recorder's drain, which may take long
        finally:
            self._shutdown(node)
        return self._report()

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
        node = Node(session, self.opt.run, "supervisor", 0, Limits.of(self.scenario))
        node.subscribe(keys.all_stats(self.opt.run), NodeStats)
        node.subscribe(keys.world_status(self.opt.run), Status)
        node.subscribe(keys.all_uavs(self.opt.run, "learning"), Learning)
        node.watch_liveliness(keys.all_alive(self.opt.run), self._on_alive)
        node.announce()
        return node

    def _await_alive(self, proc: Proc) -> None:
        """Wait for a node's liveliness token (its readiness), or fail naming what it said."""
        deadline = time.monotonic() + READY_TIMEOUT_S
        while proc.name not in self.alive and not self.stop_event.is_set():
            if (code := proc.poll()) is not None:
                failure = PrlError if code == EXIT_BAD_INPUT else RuntimeFailure
                raise failure(f"{proc.name} exited with {code} at start: {proc.last_line()}")
            if time.monotonic() > deadline:
                raise RuntimeFailure(f"{proc.name} not alive after {READY_TIMEOUT_S:.0f} s:\n{proc.tail()}")
            time.sleep(0.05)

    def _make_certs(self) -> None:
        """A CA and per-node certificates and passwords for this mission (deploy/zenoh/make_certs.sh)."""
        script = resources.files("prl.zenoh_configs").joinpath("make_certs.sh")
        env = {**os.environ, "AGENTS": str(self.scenario.world.n_uavs)}
        result = subprocess.run(["bash", str(script), str(self.opt.certs)], capture_output=True, text=True, env=env,
                                timeout=120)
        if result.returncode != 0:
            raise RuntimeFailure(f"make_certs.sh failed:\n{result.stderr[-2000:]}")
        self.console.print(f"prl up: made certificates and passwords in {self.opt.certs}")

    def mcap_files(self, since: float = 0.0) -> list[Path]:
        """This mission's recordings (RUN-UTCTIME*.mcap) in the order they were started, those written since the
        Unix time `since` (a restarted recorder starts a new one; a split one continues in parts)."""
        files = [p for p in self.opt.recordings.glob(f"{self.opt.run}-????????T??????Z*.mcap")
                 if p.stat().st_mtime >= since]
        return sorted(files, key=lambda p: (p.stat().st_mtime, p.name))

    def _on_alive(self, key: str, alive: bool) -> None:
        parsed = keys.parse_alive(key)
        if parsed:
            (self.alive.add if alive else self.alive.discard)(process_name(parsed[1], parsed[2]))

    def _watch(self, node: Node) -> None:
        live = Live(self._table(), console=self.console, refresh_per_second=2, transient=False) \
            if self.console.is_terminal else None
        last_plain = 0.0
        if live:
            live.start()
        try:
            while not self.stop_event.is_set():
                self._drain(node)
                self._check_processes()
                if self.failed or self._mission_complete():
                    break
                if live:
                    live.update(self._table())
                elif time.monotonic() - last_plain >= PLAIN_STATUS_INTERVAL_S:
                    last_plain = time.monotonic()
                    self._plain_status()
                self.stop_event.wait(0.2)
        finally:
            if live:
                live.update(self._table())
                live.stop()

    def _drain(self, node: Node) -> None:
        while (item := node.next(0.0)) is not None:
            msg = item.message
            if isinstance(msg, NodeStats):
                name = process_name(msg.role, msg.sender.rsplit("-", 1)[-1])
                previous = self.stats.get(name)
                if msg.state.startswith("write error") and (previous is None or previous.state != msg.state):
                    self.console.print(f"[red]prl up: {name}: {msg.state}; the recording stopped, the mission goes "
                                       f"on[/red]")
                if previous is not None and msg.seq < previous.seq:        # it restarted: counting from 0 again
                    self.earlier_sent.setdefault(name, []).append(previous.sent)
                self.stats[name] = msg
            elif isinstance(msg, Status):
                self.world_state = msg.state
            elif isinstance(msg, Learning):
                self.learning[keys.parse_uav(item.key)[1]] = msg

    def _mission_complete(self) -> bool:
        """Where the world runs: it finished the mission. Elsewhere: every agent of this machine finished (they
        stop when the world says the mission is done; the summary then checks their q-values are final)."""
        world = self.procs.get("world")
        if world is not None:
            return world.poll() == 0 and self.world_state == "done"
        agents = [p for n, p in self.procs.items() if n.startswith("agent")]
        return bool(agents) and all(p.state == "finished" for p in agents)

    def _final(self, k: int) -> bool:
        """Whether UAV k's last Learning message carries its final q-values (end of training, or the test)."""
        msg = self.learning.get(k)
        return msg is not None and (msg.mode == "test" or msg.step >= self.scenario.run.train_steps - 1)

    def _await_final_learning(self, node: Node) -> None:
        deadline = time.monotonic() + FINAL_LEARNING_WAIT_S
        while time.monotonic() < deadline and not all(self._final(k) for k in self._summary_uavs()):
            self._drain(node)
            time.sleep(0.05)

    def _summary_uavs(self) -> list[int]:
        """The UAVs this supervisor's summary covers: the whole team where the world runs, else its own agents."""
        return list(range(1, self.scenario.world.n_uavs + 1)) if self.opt.start_world else self.opt.agents

    def _check_processes(self) -> None:
        now = time.monotonic()
        for name, proc in self.procs.items():
            if proc.state == "backoff" and now >= proc.restart_at:
                self.console.print(f"prl up: restarting {name} (restart {proc.restarts})")
                proc.start()
                continue
            code = proc.poll()
            if proc.state != "running" or code is None:
                continue
            if code == 0 and (name.startswith("agent") or self.world_state == "done"):
                proc.state = "finished"     # an agent exits 0 when the mission is done or it was told to stop
                continue
            if code == 0:                   # a world stopped from outside before the end: it resumes when restarted
                self.console.print("[yellow]prl up: the world exited before the mission was done[/yellow]")
            if code == EXIT_BAD_INPUT:
                proc.state = "refused"
                self.failed, self.exit_code = name, EXIT_BAD_INPUT
                return
            self.console.print(f"[yellow]prl up: {name} (pid {proc.pid}) exited with {code}[/yellow]; log tail:\n"
                               f"{proc.tail()}")
            if proc.restarts >= self.opt.max_restarts:
                proc.state = "failed"
                self.failed, self.exit_code = name, 1
                return
            proc.restarts += 1
            proc.state = "backoff"
            proc.restart_at = now + BACKOFF_START_S * 2 ** (proc.restarts - 1)

    # -- stopping ---------------------------------------------------------------------------------
    def _shutdown(self, node: Node | None) -> None:
        """The world (it finishes its cycle and checkpoints before the next one), then the agents (signalled at
        once, then waited for; they checkpoint the same cycle), then the recorder for as long as it makes
        progress, then the router."""
        agents = [p for n, p in self.procs.items() if n.startswith("agent")]
        world = [self.procs["world"]] if "world" in self.procs else []
        for group in (world, agents):
            self._stop_group(group)
        recorder = self.procs.get("recorder")
        if recorder is not None:
            self._stop_recorder(recorder, node)
        if node is not None:
            node.close()
        if "router" in self.procs:
            self._stop_group([self.procs["router"]])

    def _stop_group(self, procs: list[Proc]) -> None:
        for proc in procs:
            proc.interrupt()
        deadline = time.monotonic() + STOP_TIMEOUT_S
        for proc in procs:
            if proc.popen is None:
                continue
            result = proc.wait_or_kill(deadline - time.monotonic())
            if result.startswith("KILLED"):
                self.console.print(f"[red]prl up: {proc.name}: {result}[/red]")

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
        elif code == EXIT_WRITE_FAILED:
            self.exit_code = self.exit_code or 1
            self.console.print(f"[red]prl up: the recording is incomplete: {proc.last_line()}[/red]")
            return      # its disk is full: recover it elsewhere, as the recorder's error says
        elif code == EXIT_RECORDING_INCOMPLETE:
            self.console.print(f"[red]prl up: the recorder stopped at its drain limit "
                               f"({self.opt.drain_limit_s:.0f} s) before writing everything[/red]")
        else:
            self.console.print(f"[red]prl up: recorder exited with {code}[/red]: {proc.last_line()}")
        self._recover_and_report()

    def _recover_and_report(self) -> None:
        """Rewrite each damaged recording of this session into FILE.recovered.mcap (complete and indexed), then
        count what the whole recording lost."""
        from prl.mcap_io import McapFileError, read_mcap, recover

        readable = []
        for path in self.mcap_files(since=self.started_at):
            if path.name.endswith(".recovered.mcap"):
                continue
            try:
                if read_mcap(path).complete:
                    readable.append(path)
                    continue
                dst = path.with_name(path.stem + ".recovered.mcap")
                _, count = recover(path, dst)
                self.console.print(f"prl up: {path} was damaged; recovered {count} messages into {dst}")
                readable.append(dst)
            except (McapFileError, OSError) as exc:
                self.console.print(f"[red]prl up: {path}: cannot be recovered: {exc}[/red]")
        self._report_loss(readable)

    def _report_loss(self, files: list[Path]) -> None:
        """Compare what the publishers report having sent (every start of each) with what the recording in
        `files` holds, per channel; exit status 1."""
        from prl.mcap_io import read_recordings

        self.exit_code = self.exit_code or 1
        recorded: dict[str, int] = {}
        for contents in read_recordings(files) if files else []:
            for topic, msgs in contents.by_topic().items():
                recorded[topic] = recorded.get(topic, 0) + len(msgs)
        sent: dict[str, int] = {}
        for name, stats in self.stats.items():
            for counts in [*self.earlier_sent.get(name, []), stats.sent]:
                for key, count in counts.items():
                    sent[key] = sent.get(key, 0) + count
        lost = {key: count - recorded.get(key, 0) for key, count in sorted(sent.items()) if count > recorded.get(key, 0)}
        lines = "\n".join(f"  {key}: {n} of {sent[key]} lost" for key, n in lost.items())
        self.console.print(f"[red]prl up: the recording is incomplete: at least {sum(lost.values())} messages "
                           f"lost[/red]" + (f" on {len(lost)} channels:\n{lines}" if lost else ""))

    # -- the outcome --------------------------------------------------------------------------------
    def _report(self) -> int:
        if self.failed:
            proc = self.procs[self.failed]
            if self.exit_code == EXIT_BAD_INPUT:
                self.console.print(f"[red]prl up: {self.failed} refused to run (exit {EXIT_BAD_INPUT}), so the mission "
                                   f"stopped[/red]: {proc.last_line()}")
            else:
                self.console.print(f"[red]prl up: {self.failed} failed permanently[/red]; its log ({proc.log_path}) "
                                   f"ends with:\n{proc.tail()}")
            return self.exit_code
        if self.summary is not None:
            self._print_summary()
        else:
            self.console.print("prl up: stopped before the mission finished")
        return self.exit_code

    def _write_summary(self) -> None:
        out, uavs = self.opt.out, self._summary_uavs()
        missing = [k for k in uavs if not self._final(k)]
        if missing:
            self.console.print(f"[red]prl up: no final q-values from UAVs {missing}: the summary leaves them out[/red]")
            self.exit_code = self.exit_code or 1
        have = [k for k in uavs if k not in missing]
        q_motion = [self.learning[k].q_motion for k in have]
        q_sensor = [self.learning[k].q_sensor for k in have]
        r = self.scenario.run
        if self.opt.start_world:
            result = json.loads((out / "world-result.json").read_text())
            averages = result["avg_reward_train"], result["avg_reward_test"]
        else:
            averages = float("nan"), float("nan")
        summary = summary_dict(r.seed, self.scenario.learning.td_lambda, r.train_steps, *averages, q_motion, q_sensor,
                               scenario=self.scenario.name, runner="distributed", clock=r.clock, run=self.opt.run,
                               test_steps=r.test_steps, fingerprint=self.scenario.fingerprint)
        summary["q"] = {str(k): v for k, v in zip(have, summary["q"].values())}
        if not self.opt.start_world:     # the team's averages are the world's, on its machine
            summary["avg_reward_train"] = summary["avg_reward_test"] = None
        (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
        self.summary = summary

    def _print_summary(self) -> None:
        summary, out = self.summary, self.opt.out
        have = [int(k) for k in summary["q"]]
        if self.opt.start_world:
            print(f"mission done: average reward training {summary['avg_reward_train']:.4f}, "
                  f"test {summary['avg_reward_test']:.4f}")
        else:
            print(f"mission done: UAVs {', '.join(map(str, have))} on this machine (the team's averages are in the "
                  f"world machine's summary.json)")
        for k in have[:SUMMARY_UAVS_SHOWN]:
            q = summary["q"][str(k)]
            print(f"  UAV {k}: sensor q {[round(x, 4) for x in q['sensor']]}, motion q {[round(x, 4) for x in q['motion']]}")
        if len(have) > SUMMARY_UAVS_SHOWN:
            print(f"  ... and {len(have) - SUMMARY_UAVS_SHOWN} more UAVs (every one in summary.json)")
        print(f"wrote {out}/summary.json, checkpoints in {out}/checkpoints, process logs in {out}/logs")
        for path in self.mcap_files():
            print(f"recording: {path} (open it in Foxglove; `prl inspect {path}`)")

    # -- display ----------------------------------------------------------------------------------
    def _rows(self) -> list[list[str]]:
        rows = []
        for name, proc in self.procs.items():
            st = self.stats.get(name)
            alive = "yes" if name in self.alive else ("-" if name == "router" else "no")
            rows.append([name, proc.state, st.state if st else "-", str(proc.pid or "-"), str(proc.restarts), alive,
                         str(st.step) if st else "-", f"{st.steps_per_s:.0f}" if st else "-",
                         f"{st.reward:.3f}" if st else "-", f"{st.msgs_in}/{st.msgs_out}" if st else "-",
                         (f"{st.dropped}" + (f" +{st.link_lost} link" if st.link_lost else "")) if st else "-"])
        return rows

    HEADER = ["process", "state", "node state", "pid", "restarts", "alive", "step", "steps/s", "reward", "msgs in/out", "dropped"]

    def _table(self) -> Table:
        table = Table(title=f"run {self.opt.run}: mission {self.world_state}")
        for h in self.HEADER:
            table.add_column(h, justify="right" if h not in ("process", "state", "node state") else "left")
        for row in self._rows():
            table.add_row(*row)
        return table

    def _plain_status(self) -> None:
        parts = [f"{r[0]} {r[1]} ({r[2]}) pid={r[3]} restarts={r[4]} step={r[6]} rate={r[7]}/s reward={r[8]} "
                 f"msgs={r[9]} dropped={r[10]}" for r in self._rows()]
        print(f"[{datetime.now().strftime('%H:%M:%S')}] mission {self.world_state}: " + "; ".join(parts),
              file=sys.stderr, flush=True)


def default_run_id(scenario: Scenario) -> str:
    return f"{scenario.name}-{datetime.now(timezone.utc).strftime('%Y%m%dT%H%M%SZ')}"
