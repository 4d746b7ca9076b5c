"""One command for every machine of a deployment: `prl up SCENARIO --deploy FILE --scheduler tcp://HEAD:8786` runs
each machine's part (`prl up ... --deploy FILE --machine NAME`) on the Dask worker named after that machine
(`dask worker tcp://HEAD:8786 --name NAME`), waits for them all and writes one summary of every part.

- A machine with no worker of its name is refused before anything starts (exit 2).
- Every part watches a heartbeat the head keeps in a Dask variable: Ctrl-C at the head, or a head that is gone
  (SIGKILL included), stops every part in order within `HEAD_SILENCE_S` and the part's own stop time.
- A part whose worker dies, or whose `prl up` is killed by a signal, is reported lost, with its UAVs and when; the
  others go on and the mission ends incomplete (exit 3).
- Every `STATUS_S` the head prints each running part's latest status line (what its `prl up` last printed, which
  the part hands over in a Dask variable).
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from common.errors import ExitCode, RuntimeFailure
from common.keys import uav_spec
from prl.mission.deployment import Deployment, DeploymentError
from prl.runtime.launch import prl_command
from prl.runtime.lifecycle import PARENT_ENV

HEARTBEAT_S = 1.0           # how often the head says it is there
HEAD_SILENCE_S = 5.0        # a part stops when the head has been silent this long
PART_STOP_S = 60.0          # after SIGTERM, how long a part's `prl up` may take to stop in order before it is killed
POLL_S = 0.5
STATUS_S = 5.0              # how often the head prints the parts' status
LOG_TAIL = 2000


def run_part(argv: list[str], heartbeat: str, out: str, status: str) -> dict[str, Any]:
    """On a machine's worker: its `prl up` part, stopped (SIGTERM) when the head's heartbeat goes stale or says
    stop, its latest status line handed to the head in the Dask variable `status`; its exit code, its summary.json
    and the tail of its output."""
    from distributed import Variable

    beat, shown = Variable(heartbeat), Variable(status)
    folder = Path(out)
    folder.mkdir(parents=True, exist_ok=True)
    log = folder / "prl-up.log"
    with open(log, "ab") as sink:
        proc = subprocess.Popen(prl_command("up", *argv), stdout=sink, stderr=subprocess.STDOUT,
                                stdin=subprocess.DEVNULL, env={**os.environ, PARENT_ENV: str(os.getpid())})
        stopping_since: float | None = None
        last_status = time.monotonic()
        while proc.poll() is None:
            time.sleep(POLL_S)
            if stopping_since is None and not _head_wants_it(beat):
                proc.send_signal(signal.SIGTERM)
                stopping_since = time.monotonic()
            elif stopping_since is not None and time.monotonic() - stopping_since > PART_STOP_S:
                proc.kill()
            if time.monotonic() - last_status >= STATUS_S:
                last_status = time.monotonic()
                with contextlib.suppress(Exception):      # the head reads it when it can; the part goes on
                    shown.set(_last_line(log))
    summary = folder / "summary.json"
    return {"exit": proc.returncode, "summary": json.loads(summary.read_text()) if summary.is_file() else None,
            "log": str(log), "tail": log.read_text(errors="replace")[-LOG_TAIL:]}


def _last_line(log: Path) -> str:
    with open(log, "rb") as f:
        f.seek(max(0, log.stat().st_size - LOG_TAIL))
        lines = [line.strip() for line in f.read().decode(errors="replace").splitlines() if line.strip()]
    return lines[-1][:300] if lines else "starting"


def _head_wants_it(beat: Any) -> bool:
    try:
        value = beat.get(timeout=HEAD_SILENCE_S)
    except Exception:          # noqa: BLE001 - the scheduler or head gone, a timeout: the head is not there
        return False
    return value != "stop" and time.time() - float(value) < HEAD_SILENCE_S


def run_everywhere(deployment: Deployment, argv_of: Callable[[str], list[str]], out: Path, scheduler: str,
                   say: Callable[[str], None], stop: Any) -> int:
    """Every machine's part on its worker; one summary (`out/deployment-summary.json`) of every part. Returns the
    mission's exit status: the worst of the parts', 3 (incomplete) if a part was lost."""
    from distributed import Client, Variable

    try:
        client = Client(scheduler, timeout=30)
    except OSError as exc:
        raise RuntimeFailure(f"--scheduler {scheduler}: cannot reach the Dask scheduler ({exc})") from None
    try:
        workers = {info.get("name"): address
                   for address, info in client.scheduler_info(n_workers=-1)["workers"].items()}
        missing = [m for m in deployment.machines if m not in workers]
        if missing:
            raise DeploymentError(f"--scheduler {scheduler}: no Dask worker named {', '.join(missing)} (workers: "
                                  f"{', '.join(map(str, workers)) or 'none'}); start one on each machine with "
                                  f"`dask worker {scheduler} --name NAME`")
        heartbeat = f"prl-{deployment.run}-head"
        beat = Variable(heartbeat, client=client)
        beat.set(str(time.time()))
        status = {m: Variable(f"{heartbeat}-status-{m}", client=client) for m in deployment.machines}
        for variable in status.values():
            variable.set("starting")
        started = time.time()
        futures = {m: client.submit(run_part, argv_of(m), heartbeat, str(out / m), status[m].name,
                                    key=f"prl-{deployment.run}-{m}", workers=[workers[m]], allow_other_workers=False,
                                    pure=False, retries=0)
                   for m in deployment.machines}
        say(f"prl up: {len(futures)} machines' parts started on their Dask workers ({', '.join(futures)})")
        parts = _await_parts(client, futures, {m: workers[m] for m in futures}, beat, status, say, stop, started,
                             deployment)
    finally:
        client.close()
    return _write_summary(deployment, parts, out, say)


def _await_parts(client: Any, futures: dict[str, Any], addresses: dict[str, str], beat: Any, status: dict[str, Any],
                 say: Callable[[str], None], stop: Any, started: float, deployment: Deployment
                 ) -> dict[str, dict[str, Any]]:
    """Each part's result as it ends. A part whose worker left the cluster is lost at once (its task, bound to that
    worker, would wait for it forever); so is one whose `prl up` a signal killed."""
    parts: dict[str, dict[str, Any]] = {}
    stopped = False
    last_status = time.monotonic()
    while len(parts) < len(futures):
        asked_to_stop = stop.wait(HEARTBEAT_S)
        try:
            if asked_to_stop and not stopped:
                say("prl up: stopping every machine's part")
                beat.set("stop")
                stopped = True
            elif not stopped:
                beat.set(str(time.time()))
            present = set(client.scheduler_info(n_workers=-1)["workers"])
        except (OSError, TimeoutError) as exc:    # the scheduler is gone: no part can report, each stops alone
            for m in futures:
                if m not in parts:
                    parts[m] = _lost(m, f"the Dask scheduler is gone ({exc})", started, deployment, say)
            break
        if time.monotonic() - last_status >= STATUS_S:
            last_status = time.monotonic()
            _show_status({m: v for m, v in status.items() if m not in parts}, say)
        for m, future in futures.items():
            if m in parts:
                continue
            if future.done():
                try:
                    result = future.result()
                except Exception as exc:      # noqa: BLE001 - the task failed on its worker: that part is lost
                    reason = f"{type(exc).__name__}: {exc}"
                else:
                    if result["exit"] >= 0:
                        parts[m] = result
                        say(f"prl up: machine {m}'s part exited {result['exit']}")
                        continue
                    reason = f"its prl up was killed by {signal.Signals(-result['exit']).name}"
            elif addresses[m] not in present:
                future.cancel()
                reason = f"its Dask worker {addresses[m]} left the cluster"
            else:
                continue
            parts[m] = _lost(m, reason, started, deployment, say)
    return parts


def _show_status(status: dict[str, Any], say: Callable[[str], None]) -> None:
    """One line per running part: what its `prl up` last printed."""
    for m, variable in status.items():
        try:
            line = variable.get(timeout=1)
        except Exception:     # noqa: BLE001 - a status not read in time is only not shown; the mission goes on
            line = "(no status)"
        say(f"prl up: {m}: {line}")


def _lost(machine: str, reason: str, started: float, deployment: Deployment, say: Callable[[str], None]
          ) -> dict[str, Any]:
    uavs = deployment.part(machine).uavs
    after = round(time.time() - started, 1)
    say(f"prl up: machine {machine} lost after {after} s ({reason}); its UAVs "
        f"{uav_spec(list(uavs)) if uavs else 'none'} are missing from the mission")
    return {"exit": None, "lost": reason, "lost_after_s": after, "uavs": uav_spec(list(uavs)) if uavs else "",
            "summary": None}


def _write_summary(deployment: Deployment, parts: dict[str, dict[str, Any]], out: Path,
                   say: Callable[[str], None]) -> int:
    codes = [p["exit"] for p in parts.values()]
    lost = [m for m, p in parts.items() if p["exit"] is None]
    if any(c == ExitCode.BAD_INPUT for c in codes):
        code = ExitCode.BAD_INPUT
    elif any(c not in (None, ExitCode.OK, ExitCode.INCOMPLETE) for c in codes):
        code = ExitCode.FAILED
    elif lost or any(c == ExitCode.INCOMPLETE for c in codes):
        code = ExitCode.INCOMPLETE
    else:
        code = ExitCode.OK
    out.mkdir(parents=True, exist_ok=True)
    summary = {"deployment": deployment.describe(), "exit": int(code), "lost": lost, "parts": parts}
    (out / "deployment-summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    say(f"prl up: every machine's part in {out / 'deployment-summary.json'}; mission exit {int(code)}")
    return code
