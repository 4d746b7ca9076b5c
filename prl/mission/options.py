"""What `prl up` was asked to run, as typed values (the command line is parsed once, in prl.cli)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from prl.runtime.lifecycle import DRAIN_LIMIT_S, MAX_RESTARTS


@dataclass(frozen=True)
class UpOptions:
    scenario_spec: str | None              # the scenario as given: a built-in name or a file (None: the paper's)
    overrides: dict[str, Any]              # `section.field` -> value, every process given the same
    out: Path
    run: str
    listen: str | None                     # the endpoint of the router it starts (None: a free 127.0.0.1 port)
    connect: str | None                    # a running router to use instead of starting one
    agents: list[int]
    start_world: bool
    agents_per_process: int = 1
    link: list[str] = field(default_factory=list)
    max_restarts: int = MAX_RESTARTS
    record: bool = True
    foxglove_port: int | None = None
    certs: Path | None = None
    drain_limit_s: float = DRAIN_LIMIT_S
    resumed: bool = False
    record_to: Path | None = None          # where the recorder writes (default: out)
    split_size_mb: float | None = None     # the recording's next file after this many megabytes
    split_duration_s: float | None = None  # ... or after this many seconds of log time
    policy_state: Path | None = None       # the saved state the team's outside (module:Class) policy loads
    deployment: dict[str, Any] | None = None   # the deployment file's machines (`--deploy`), for summary.json

    @property
    def recordings(self) -> Path:
        return self.record_to or self.out
