"""The mission's OS processes: `Proc`, one process started with its own log file per start and told to die with
the supervisor; `ProcessManager`, which starts, watches, restarts with backoff and stops them in order."""

from __future__ import annotations

import os
import signal
import subprocess
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import IO

from common.errors import ExitCode
from prl.runtime.launch import launch
from prl.runtime.lifecycle import PARENT_ENV

LOG_TAIL_LINES = 15
BACKOFF_START_S = 0.5
STOP_TIMEOUT_S = 5.0


def is_agent_process(name: str) -> bool:
    """An agent process: `agent-K` (one UAV) or `host-A-B` (an agent host)."""
    return name.startswith(("agent-", "host-"))


@dataclass
class Proc:
    """A process of the mission: `name`, its command line and the folder its logs go to."""

    name: str
    argv: list[str]
    log_dir: Path
    popen: subprocess.Popen | None = None
    starts: int = 0
    restarts: int = 0
    state: str = "pending"
    restart_at: float = 0.0
    log_path: Path | None = None
    _log: IO[bytes] | None = None

    def start(self) -> None:
        """Start it, logging to NAME.log the first time and NAME.restartN.log after, N counting every start the
        folder has seen (a resumed mission's too): a log is never appended to or overwritten."""
        self.log_dir.mkdir(parents=True, exist_ok=True)
        self._close_log()
        n = 0
        while (path := self.log_dir / f"{self.name}{f'.restart{n}' if n else ''}.log").exists():
            n += 1
        self.log_path = path
        self._log = open(path, "xb")
        env = {**os.environ, PARENT_ENV: str(os.getpid())}
        self.popen = launch(self.argv, self._log, start_new_session=True, env=env)
        self.starts += 1
        self.state = "running"

    @property
    def pid(self) -> int | None:
        return self.popen.pid if self.popen else None

    def poll(self) -> int | None:
        return self.popen.poll() if self.popen else None

    def interrupt(self) -> bool:
        """SIGINT (the node's clean stop) if it is running; True if it was."""
        if self.popen is None or self.popen.poll() is not None:
            return False
        self.popen.send_signal(signal.SIGINT)
        return True

    def wait_or_kill(self, timeout_s: float) -> str:
        """Wait for it to exit, SIGKILL after `timeout_s`; returns how it ended."""
        if self.popen is None:
            return "not started"
        try:
            self.popen.wait(max(timeout_s, 0.0))
            result = f"stopped (exit {self.popen.returncode})"
        except subprocess.TimeoutExpired:
            self.popen.kill()
            self.popen.wait(5)
            result = f"KILLED: did not exit within {timeout_s:.0f} s"
        self.state = "stopped"
        self._close_log()
        return result

    def tail(self, lines: int = LOG_TAIL_LINES) -> str:
        if self.log_path is None:
            return ""
        try:
            return "\n".join(self.log_path.read_text(errors="replace").splitlines()[-lines:])
        except OSError:
            return ""

    def last_line(self) -> str:
        return self.tail(1) or "(its log is empty)"

    def _close_log(self) -> None:
        if self._log is not None:
            self._log.close()
            self._log = None


class ProcessManager:
    """Starts, watches, restarts with exponential backoff (up to `max_restarts` times) and stops the processes;
    `say` prints what happens to them."""

    def __init__(self, procs: dict[str, Proc], max_restarts: int, say: Callable[[str], None]):
        self.procs, self.max_restarts, self.say = procs, max_restarts, say

    def start_pending(self) -> None:
        for proc in self.procs.values():
            if proc.state == "pending":
                proc.start()

    def agents(self) -> list[Proc]:
        return [p for n, p in self.procs.items() if is_agent_process(n)]

    def check(self, mission_done: bool) -> tuple[str, ExitCode] | None:
        """Restart the crashed processes whose backoff is over and schedule the newly crashed; returns (name,
        exit status for `prl up`) of one that failed for good: it refused its configuration (exit 2, never
        restarted) or crashed `max_restarts` times (1)."""
        now = time.monotonic()
        for name, proc in self.procs.items():
            if proc.state == "backoff" and now >= proc.restart_at:
                self.say(f"prl up: restarting {name} (restart {proc.restarts})")
                proc.start()
                continue
            code = proc.poll()
            if proc.state != "running" or code is None:
                continue
            if code == 0 and (is_agent_process(name) or mission_done):
                proc.state = "finished"     # an agent exits 0 when the mission is done or it was told to stop
                continue
            if code == ExitCode.INCOMPLETE and name == "world" and mission_done:
                proc.state = "finished"     # to its end, without part of its team: the summary says who
                continue
            if code == ExitCode.WORLD_LOST and is_agent_process(name):
                proc.state = "world lost"   # restarting it would not bring its world back
                self.say(f"[red]prl up: {name} lost its world[/red]: {proc.last_line()}")
                return name, ExitCode.INCOMPLETE
            if code == 0:                   # a world stopped from outside before the end: it resumes when restarted
                self.say("[yellow]prl up: the world exited before the mission was done[/yellow]")
            if code == ExitCode.BAD_INPUT:
                proc.state = "refused"
                return name, ExitCode.BAD_INPUT
            self.say(f"[yellow]prl up: {name} (pid {proc.pid}) exited with {code}[/yellow]; log tail:\n{proc.tail()}")
            if proc.restarts >= self.max_restarts:
                proc.state = "failed"
                return name, ExitCode.FAILED
            proc.restarts += 1
            proc.state = "backoff"
            proc.restart_at = now + BACKOFF_START_S * 2 ** (proc.restarts - 1)
        return None

    def stop(self, names: list[str]) -> None:
        """Signal every named process at once, then wait for each, killing those not out within STOP_TIMEOUT_S."""
        procs = [self.procs[n] for n in names if n in self.procs]
        for proc in procs:
            proc.interrupt()
        deadline = time.monotonic() + STOP_TIMEOUT_S
        for proc in procs:
            if proc.popen is None:
                continue
            result = proc.wait_or_kill(deadline - time.monotonic())
            if result.startswith("KILLED"):
                self.say(f"[red]prl up: {proc.name}: {result}[/red]")
