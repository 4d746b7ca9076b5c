"""Every zenoh key expression of a run, built here and only here. UAV ids are 1-based.

    prl/{run}/uav/{k}/sensors    world -> agent k        Sensors
    prl/{run}/uav/{k}/cmd        agent k -> world        Command
    prl/{run}/uav/{k}/beacon     agent k -> peers        Beacon
    prl/{run}/uav/{k}/learning   agent k -> anyone       Learning
    prl/{run}/world/state        world -> anyone         WorldState (ground truth)
    prl/{run}/world/status       world -> agents, supervisor   Status (waiting / running / done)
    prl/{run}/world/info         world queryable: the scenario, for late joiners and the recorder
    prl/{run}/stats/{role}/{id}  every node              NodeStats
    prl/{run}/alive/{role}/{id}  every node              liveliness token
"""

from __future__ import annotations

import re

from common.errors import PrlError

PREFIX = "prl"
_RUN_ID = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$")
UAV_TOPICS = ("sensors", "cmd", "beacon", "learning")


class KeyExpressionError(PrlError):
    """A run id or key that is not one of ours."""


def check_run(run: str) -> str:
    """A run id is one key chunk: letters, digits, '_', '-', '.' (no '/', '*', '$')."""
    if not _RUN_ID.match(run):
        raise KeyExpressionError(f"run id {run!r}: use 1-64 letters, digits, '_', '-' or '.', starting with a letter or digit")
    return run


def uav(run: str, k: int, topic: str) -> str:
    if topic not in UAV_TOPICS:
        raise KeyExpressionError(f"unknown UAV topic {topic!r}")
    return f"{PREFIX}/{run}/uav/{int(k)}/{topic}"


def sensors(run: str, k: int) -> str:
    return uav(run, k, "sensors")


def cmd(run: str, k: int) -> str:
    return uav(run, k, "cmd")


def beacon(run: str, k: int) -> str:
    return uav(run, k, "beacon")


def learning(run: str, k: int) -> str:
    return uav(run, k, "learning")


def all_uavs(run: str, topic: str) -> str:
    """The wildcard for one topic of every UAV, e.g. every beacon."""
    return f"{PREFIX}/{run}/uav/*/{topic}"


def world_state(run: str) -> str:
    return f"{PREFIX}/{run}/world/state"


def world_status(run: str) -> str:
    return f"{PREFIX}/{run}/world/status"


def world_info(run: str) -> str:
    return f"{PREFIX}/{run}/world/info"


def stats(run: str, role: str, ident: int | str) -> str:
    return f"{PREFIX}/{run}/stats/{role}/{ident}"


def all_stats(run: str) -> str:
    return f"{PREFIX}/{run}/stats/**"


def alive(run: str, role: str, ident: int | str) -> str:
    return f"{PREFIX}/{run}/alive/{role}/{ident}"


def all_alive(run: str, role: str = "*") -> str:
    return f"{PREFIX}/{run}/alive/{role}/*"


def everything(run: str) -> str:
    """Everything of a run (the recorder's subscription)."""
    return f"{PREFIX}/{run}/**"


def parse_uav(key: str) -> tuple[str, int, str] | None:
    """(run, k, topic) of a UAV key, or None if it is not one."""
    parts = key.split("/")
    if len(parts) == 5 and parts[0] == PREFIX and parts[2] == "uav" and parts[4] in UAV_TOPICS and parts[3].isdigit():
        return parts[1], int(parts[3]), parts[4]
    return None


def parse_alive(key: str) -> tuple[str, str, str] | None:
    """(run, role, id) of a liveliness key, or None."""
    parts = key.split("/")
    if len(parts) == 5 and parts[0] == PREFIX and parts[2] == "alive":
        return parts[1], parts[3], parts[4]
    return None


def sender_of(key: str) -> str | None:
    """The only sender allowed to publish on `key`: "world", "agent-K", or None when any node may (stats)."""
    parsed = parse_uav(key)
    if parsed:
        return "world" if parsed[2] == "sensors" else f"agent-{parsed[1]}"
    parts = key.split("/")
    if len(parts) == 4 and parts[0] == PREFIX and parts[2] == "world":
        return "world"
    if len(parts) == 5 and parts[0] == PREFIX and parts[2] == "stats":
        return "world" if parts[3] == "world" else f"{parts[3]}-{parts[4]}"
    return None
