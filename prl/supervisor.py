"""`prl up`: start the router, the world and one agent per UAV as OS processes, watch and restart them,
show a live status table, and stop everything in order.

Every process's output goes to {out}/logs/{name}.log. A crashed process is restarted with exponential
backoff up to `MAX_RESTARTS` times (an agent resumes from its checkpoint); after that the supervisor
stops everything and exits 1, naming the process. Ctrl-C / SIGTERM stops agents first (they save their
checkpoints), then the world, then the router, each within `STOP_TIMEOUT_S` or killed and reported.
When the mission is done it writes summary.json, the same contract as `prl train`.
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
from typing import Any

from rich.console import Console
from rich.live import Live
from rich.table import Table

from agent.checkpoint import checkpoint_name, load_checkpoint
from common import keys
from common.bus import Node, load_config, open_session
from common.config import Scenario
from common.errors import PrlError
from common.messages import Limits, NodeStats, Status
from prl.train import summary_dict

MAX_RESTARTS = 5
BACKOFF_START_S = 0.5
STOP_TIMEOUT_S = 5.0
READY_TIMEOUT_S = 15.0
PLAIN_STATUS_INTERVAL_S = 5.0
LOG_TAIL_LINES = 15


def process_name(role: str, ident: str) -> str:
    """The supervisor's name for a node: "world", "recorder", or "agent-K"."""
    return f"{role}-{ident}" if role == "agent" else role


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@dataclass
class Proc:
    """One supervised OS process."""

    name: str
    argv: list[str]
    log_path: Path
    restartable: bool = True
    popen: subprocess.Popen | None = None
    restarts: int = 0
    state: str = "pending"
    restart_at: float = 0.0
    log_file: Any = None

    def start(self) -> None:
        self.log_path.parent.mkdir(parents=True, exist_ok=True)
        self.log_file = open(self.log_path, "ab")
        self.popen = subprocess.Popen(self.argv, stdout=self.log_file, stderr=subprocess.STDOUT,
                                      stdin=subprocess.DEVNULL, start_new_session=True)
        self.state = "running"

    @property
    def pid(self) -> int | None:
        return self.popen.pid if self.popen else None

    def poll(self) -> int | None:
        return self.popen.poll() if self.popen else None

    def stop(self, timeout_s: float) -> str:
        """SIGINT, wait, then SIGKILL; returns how it ended."""
        if self.popen is None or self.popen.poll() is not None:
            return "not running"
        self.popen.send_signal(signal.SIGINT)
        try:
            self.popen.wait(timeout_s)
            result = f"stopped (exit {self.popen.returncode})"
        except subprocess.TimeoutExpired:
            self.popen.kill()
            self.popen.wait(5)
            result = f"KILLED: did not exit within {timeout_s:.0f} s"
        self.state = "stopped"
        return result

    def tail(self, lines: int = LOG_TAIL_LINES) -> str:
        try:
            return "\n".join(self.log_path.read_text(errors="replace").splitlines()[-lines:])
        except OSError:
            return ""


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
    foreground_status: bool = True
    extra_agent_args: dict[int, list[str]] = field(default_factory=dict)


class Supervisor:
    def __init__(self, scenario: Scenario, options: UpOptions):
        self.scenario, self.opt = scenario, options
        self.console = Console(stderr=True)
        self.stop_event = threading.Event()
        self.procs: dict[str, Proc] = {}
        self.stats: dict[str, NodeStats] = {}
        self.alive: set[str] = set()
        self.world_state = "starting"
        self.failed: str | None = None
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
        logs, run = self.opt.out / "logs", self.opt.run
        secure = ["--secure", str(self.opt.certs)] if self.opt.certs is not None else []
        common = [*self._scenario_argv(), "--run", run, "--connect", self.endpoint, *secure]
        if not self.opt.connect:
            links = [arg for ep in self.opt.link for arg in ("--connect", ep)]
            self.procs["router"] = Proc("router", self._cli("router", "--listen", self.endpoint, *links, *secure),
                                        logs / "router.log")
        if self.opt.record:
            live = ["--foxglove", str(self.opt.foxglove_port)] if self.opt.foxglove_port is not None else []
            self.procs["recorder"] = Proc("recorder", self._cli("record", *common, "--out", str(self.opt.out), *live),
                                          logs / "recorder.log")
        if self.opt.start_world:
            world_ckpt = self.opt.out / "checkpoints" / "world.ckpt.json"
            self.procs["world"] = Proc("world", self._cli("world", *common, "--out", str(self.opt.out),
                                                          "--checkpoint", str(world_ckpt)), logs / "world.log")
        for k in self.opt.agents:
            ckpt = self.opt.out / "checkpoints" / checkpoint_name(k)
            self.procs[f"agent-{k}"] = Proc(f"agent-{k}", self._cli(
                "agent", *common, "--uav", str(k), "--checkpoint", str(ckpt), *self.opt.extra_agent_args.get(k, [])),
                logs / f"agent-{k}.log")

    # -- running ----------------------------------------------------------------------------------
    def run(self) -> int:
        if self.opt.certs is not None and not (self.opt.certs / "ca.pem").is_file():
            self._make_certs()
        self._plan()
        stale = self.opt.out / "checkpoints" / "world.ckpt.json"
        if stale.is_file():   # a fresh mission; only a restarted world resumes
            stale.unlink()
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, lambda *_: self.stop_event.set())
        self.console.print(f"[bold]prl up[/bold]: run [cyan]{self.opt.run}[/cyan], scenario {self.scenario.name}, "
                           f"clock {self.scenario.run.clock}, router {self.endpoint}, output {self.opt.out}")
        node = None
        try:
            if "router" in self.procs:
                self.procs["router"].start()
                self._wait_ready(self.procs["router"])
            config = load_config("client", connect=[self.endpoint], certs=self.opt.certs, identity="supervisor")
            session = open_session(config, "supervisor", self.stop_event)
            node = Node(session, self.opt.run, "supervisor", 0, Limits.of(self.scenario))
            node.subscribe(keys.all_stats(self.opt.run), NodeStats)
            node.subscribe(keys.world_status(self.opt.run), Status)
            node.watch_liveliness(f"{keys.PREFIX}/{self.opt.run}/alive/**", self._on_alive)
            node.announce()
            if "recorder" in self.procs:
                self.procs["recorder"].start()
                self._wait_ready(self.procs["recorder"], "RECORDING")
                for line in self.procs["recorder"].tail(20).splitlines():
                    if line.startswith("LIVE "):
                        self.console.print(f"prl up: live view on {line[5:]}")
            for name, proc in self.procs.items():
                if proc.state == "pending":
                    proc.start()
            self._watch(node)
        finally:
            self._shutdown(node)
        if self.failed:
            self.console.print(f"[red]prl up: {self.failed} failed permanently[/red]; its log "
                               f"({self.procs[self.failed].log_path}) ends with:\n{self.procs[self.failed].tail()}")
            return 1
        if self.world_state == "done":
            self._summarise()
        else:
            self.console.print("prl up: stopped before the mission finished")
        return 0

    def _make_certs(self) -> None:
        """A CA and per-node certificates and passwords for this mission (deploy/zenoh/make_certs.sh)."""
        script = resources.files("prl.zenoh_configs").joinpath("make_certs.sh")
        env = {**os.environ, "AGENTS": str(self.scenario.world.n_uavs)}
        result = subprocess.run(["bash", str(script), str(self.opt.certs)], capture_output=True, text=True, env=env,
                                timeout=120)
        if result.returncode != 0:
            raise PrlError(f"make_certs.sh failed:\n{result.stderr[-2000:]}")
        self.console.print(f"prl up: made certificates and passwords in {self.opt.certs}")

    def _wait_ready(self, proc: Proc, word: str = "READY") -> None:
        deadline = time.monotonic() + READY_TIMEOUT_S
        while time.monotonic() < deadline and not self.stop_event.is_set():
            if word in proc.tail(5):
                return
            if proc.poll() is not None:
                raise PrlError(f"{proc.name} exited with {proc.poll()} at start:\n{proc.tail()}")
            time.sleep(0.05)
        raise PrlError(f"{proc.name} not ready after {READY_TIMEOUT_S:.0f} s:\n{proc.tail()}")

    def mcap_files(self) -> list[str]:
        """The MCAP files the recorder reported writing, in order (a restarted recorder starts a new one)."""
        proc = self.procs.get("recorder")
        if proc is None:
            return []
        return [line.split(" ", 1)[1] for line in proc.tail(10_000).splitlines() if line.startswith("RECORDING ")]

    def _on_alive(self, key: str, alive: bool) -> None:
        parsed = keys.parse_alive(key)
        if parsed:
            (self.alive.add if alive else self.alive.discard)(process_name(parsed[1], parsed[2]))

    def _watch(self, node: Node) -> None:
        live = Live(self._table(), console=self.console, refresh_per_second=2, transient=False) \
            if self.console.is_terminal and self.opt.foreground_status else None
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
                self.stats[process_name(msg.role, msg.sender.rsplit("-", 1)[-1])] = msg
            elif isinstance(msg, Status):
                self.world_state = msg.state

    def _mission_complete(self) -> bool:
        world = self.procs.get("world")
        if world is not None:
            return world.poll() == 0 and self.world_state == "done"
        return self.world_state == "done"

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
            if code == 0 and name.startswith("agent") and self.world_state == "done":
                proc.state = "finished"
                continue
            if code == 0 and name == "world":
                proc.state = "finished"
                continue
            self.console.print(f"[yellow]prl up: {name} (pid {proc.pid}) exited with {code}[/yellow]; log tail:\n"
                               f"{proc.tail()}")
            if proc.restarts >= self.opt.max_restarts or not proc.restartable:
                proc.state = "failed"
                self.failed = name
                return
            proc.restarts += 1
            proc.state = "backoff"
            proc.restart_at = now + BACKOFF_START_S * 2 ** (proc.restarts - 1)

    # -- stopping ---------------------------------------------------------------------------------
    def _shutdown(self, node: Node | None) -> None:
        order = [n for n in self.procs if n.startswith("agent")] + ["world", "recorder", "router"]
        if node is not None:
            node.close()
        for name in order:
            proc = self.procs.get(name)
            if proc is None:
                continue
            result = proc.stop(STOP_TIMEOUT_S)
            if result.startswith("KILLED"):
                self.console.print(f"[red]prl up: {name}: {result}[/red]")
            if proc.log_file:
                proc.log_file.close()

    # -- display ----------------------------------------------------------------------------------
    def _rows(self) -> list[list[str]]:
        rows = []
        for name, proc in self.procs.items():
            st = self.stats.get(name)
            alive = "yes" if name in self.alive else ("-" if name == "router" else "no")
            rows.append([name, proc.state, str(proc.pid or "-"), str(proc.restarts), alive,
                         str(st.step) if st else "-", f"{st.steps_per_s:.0f}" if st else "-",
                         f"{st.reward:.3f}" if st else "-", f"{st.msgs_in}/{st.msgs_out}" if st else "-",
                         str(st.dropped) if st else "-"])
        return rows

    HEADER = ["process", "state", "pid", "restarts", "alive", "step", "steps/s", "reward", "msgs in/out", "dropped"]

    def _table(self) -> Table:
        table = Table(title=f"run {self.opt.run}: mission {self.world_state}")
        for h in self.HEADER:
            table.add_column(h, justify="right" if h not in ("process", "state") else "left")
        for row in self._rows():
            table.add_row(*row)
        return table

    def _plain_status(self) -> None:
        parts = [f"{r[0]} {r[1]} pid={r[2]} restarts={r[3]} step={r[5]} rate={r[6]}/s reward={r[7]} "
                 f"msgs={r[8]} dropped={r[9]}" for r in self._rows()]
        print(f"[{datetime.now().strftime('%H:%M:%S')}] mission {self.world_state}: " + "; ".join(parts),
              file=sys.stderr, flush=True)

    def _summarise(self) -> None:
        out = self.opt.out
        result = json.loads((out / "world-result.json").read_text())
        q_motion, q_sensor, ids = [], [], []
        for k in range(1, self.scenario.world.n_uavs + 1):
            path = out / "checkpoints" / checkpoint_name(k)
            if path.is_file():
                ckpt = load_checkpoint(path)
                ids.append(k)
                q_motion.append(ckpt.q_motion)
                q_sensor.append(ckpt.q_sensor)
        r = self.scenario.run
        summary = summary_dict(r.seed, self.scenario.learning.td_lambda, r.train_steps, result["avg_reward_train"],
                               result["avg_reward_test"], q_motion, q_sensor, scenario=self.scenario.name,
                               runner="distributed", clock=r.clock, run=self.opt.run, test_steps=r.test_steps)
        summary["q"] = {str(k): v for k, v in zip(ids, summary["q"].values())}
        (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
        print(f"mission done: average reward training {summary['avg_reward_train']:.4f}, "
              f"test {summary['avg_reward_test']:.4f}")
        print(f"wrote {out}/summary.json, checkpoints in {out}/checkpoints, process logs in {out}/logs")
        for path in self.mcap_files():
            print(f"recording: {path} (open it in Foxglove; `prl inspect {path}`)")


def default_run_id(scenario: Scenario) -> str:
    return f"{scenario.name}-{datetime.now(timezone.utc).strftime('%Y%m%dT%H%M%SZ')}"
