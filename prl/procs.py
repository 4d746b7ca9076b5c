"""One supervised OS process: started with its own log file per start, told to die with the supervisor."""

from __future__ import annotations

import os
import signal
import subprocess
from dataclasses import dataclass
from pathlib import Path
from typing import IO

from prl.lifecycle import PARENT_ENV

LOG_TAIL_LINES = 15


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
        self.popen = subprocess.Popen(self.argv, stdout=self._log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                      start_new_session=True, env=env)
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
