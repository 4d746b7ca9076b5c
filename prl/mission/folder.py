"""A mission's output folder: fresh unless resumed, and never mixed with another mission's state.

`prl up` claims its folder before it starts anything. A fresh mission needs a folder that holds no
mission (no checkpoints, summary, results or recordings); it writes `mission.json` (run id, scenario
fingerprint and canonical TOML). `--resume` continues the mission `mission.json` names, and only with
the same resolved scenario.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path

from common.config import Scenario, check_same_scenario
from common.errors import MismatchError

MISSION_FILE = "mission.json"


@dataclass(frozen=True)
class Mission:
    """Where a mission writes and which mission it is."""

    out: Path
    run: str
    resumed: bool


def mission_contents(out: Path) -> list[str]:
    """What of a mission is in `out`, in words (empty: nothing)."""
    found = []
    ckpts = sorted((out / "checkpoints").glob("*.ckpt.json")) if (out / "checkpoints").is_dir() else []
    if ckpts:
        found.append(f"{len(ckpts)} checkpoint{'s' * (len(ckpts) > 1)} ({', '.join(p.name for p in ckpts[:4])}"
                     f"{', ...' if len(ckpts) > 4 else ''})")
    for name in (MISSION_FILE, "summary.json", "world-result.json"):
        if (out / name).is_file():
            found.append(name)
    recordings = sorted(out.glob("*.mcap"))
    if recordings:
        found.append(f"{len(recordings)} recording{'s' * (len(recordings) > 1)} ({recordings[0].name}"
                     f"{', ...' if len(recordings) > 1 else ''})")
    return found


def recording_pattern(run: str) -> str:
    """The names of a run's recordings (prl.recording.recorder.default_path): RUN-UTCTIME[-N][.partK].mcap."""
    return f"{run}-????????T??????Z*.mcap"


def claim(out: Path, run: str | None, scenario: Scenario, resume: bool, default_run: str,
          record_to: Path | None = None) -> Mission:
    """Claim `out` for a fresh mission (refused when it already holds one, or when `record_to` already holds
    recordings of its run id) or for resuming the mission it holds (refused when there is none, it is finished,
    or its scenario or run id is another); MismatchError says why."""
    if resume:
        return _resume(out, run, scenario)
    found = mission_contents(out)
    if found:
        raise MismatchError(f"{out} already holds a mission: {'; '.join(found)}. Continue it with --resume, "
                            f"or give a new folder with --out")
    run = run or default_run
    stale = sorted(record_to.glob(recording_pattern(run))) if record_to is not None else []
    if stale:
        raise MismatchError(f"--record-to {record_to} already holds recordings of run {run} ({stale[0].name}"
                            f"{', ...' if len(stale) > 1 else ''}); give another --run or another folder")
    out.mkdir(parents=True, exist_ok=True)
    record = {"run": run, "fingerprint": scenario.fingerprint, "scenario": scenario.name,
              "scenario_toml": scenario.canonical_toml(), "started": datetime.now(timezone.utc).isoformat()}
    (out / MISSION_FILE).write_text(json.dumps(record, indent=2) + "\n")
    return Mission(out, run, resumed=False)


def _resume(out: Path, run: str | None, scenario: Scenario) -> Mission:
    path = out / MISSION_FILE
    try:
        record = json.loads(path.read_text())
        recorded_run, fingerprint, toml = str(record["run"]), str(record["fingerprint"]), str(record["scenario_toml"])
    except FileNotFoundError:
        raise MismatchError(f"--resume: {out} holds no mission to resume (no {MISSION_FILE})") from None
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise MismatchError(f"--resume: {path}: not a mission file ({exc})") from None
    finished = [name for name in ("summary.json", "world-result.json") if (out / name).is_file()]
    if finished:
        raise MismatchError(f"--resume: the mission in {out} is finished ({', '.join(finished)}); start a new one "
                            f"in another folder")
    if run is not None and run != recorded_run:
        raise MismatchError(f"--resume: --run {run} here, {recorded_run} in {path}")
    check_same_scenario(scenario, fingerprint, toml, path.name, "--resume")
    return Mission(out, recorded_run, resumed=True)
