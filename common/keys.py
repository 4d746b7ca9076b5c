"""Every zenoh key expression of a run, declared once in `TOPICS` and built and parsed here only. UAV ids are
1-based. The table (`prl messages` prints it):

    prl/{run}/uav/{k}/sensors    world -> agent k        Sensors
    prl/{run}/uav/{k}/cmd        agent k -> world        Command
    prl/{run}/uav/{k}/beacon     agent k -> peers        Beacon
    prl/{run}/uav/{k}/learning   agent k -> anyone       Learning
    prl/{run}/world/state        world -> anyone         WorldState (ground truth)
    prl/{run}/world/status       world -> agents, supervisor   Status (waiting / running / done)
    prl/{run}/world/info         world queryable: the scenario, for late joiners and the recorder
    prl/{run}/stats/{role}/{id}  every node              NodeStats
    prl/{run}/alive/{role}/{id}  every node              liveliness token

Builders (`sensors`, `cmd`, ...), wildcards (`all_uavs`, `all_stats`, ...), `parse`, `sender_of`, `message_type_name`
and `with_run` are all derived from the table.
"""

from __future__ import annotations

import functools
import re
from dataclasses import dataclass

from common.errors import PrlError

PREFIX = "prl"
_RUN_ID = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$")
KEYS_CACHED = 1 << 16     # keys remembered by key(), parse() and sender_of(): every key of a 10 000-UAV team


class KeyExpressionError(PrlError):
    """A run id or key that is not one of ours."""


@dataclass(frozen=True)
class Topic:
    """One kind of key: its pattern after `prl/{run}/` (chunks; `{k}` a UAV id, `{role}`/`{id}` a node), the
    message type published on it (None: not a message key), who publishes it and what it is for."""

    name: str
    pattern: tuple[str, ...]
    message: str | None
    publisher: str          # "world", "agent" (agent k on UAV k's keys), "node" (the node the key names)
    doc: str


TOPICS: tuple[Topic, ...] = (
    Topic("sensors", ("uav", "{k}", "sensors"), "Sensors", "world", "what UAV k senses, per phase"),
    Topic("cmd", ("uav", "{k}", "cmd"), "Command", "agent", "UAV k's move destination or camera target"),
    Topic("beacon", ("uav", "{k}", "beacon"), "Beacon", "agent", "UAV k's pose, aim and tracked targets, to peers"),
    Topic("learning", ("uav", "{k}", "learning"), "Learning", "agent", "UAV k's reward, epsilon and q-values"),
    Topic("state", ("world", "state"), "WorldState", "world", "ground truth after each cycle"),
    Topic("status", ("world", "status"), "Status", "world", "where the mission is, and its scenario fingerprint"),
    Topic("info", ("world", "info"), None, "world", "queryable: the scenario (JSON), for joiners and recorders"),
    Topic("stats", ("stats", "{role}", "{id}"), "NodeStats", "node", "every node's counters, about once a second"),
    Topic("alive", ("alive", "{role}", "{id}"), None, "node", "every node's liveliness token"),
)
BY_NAME = {t.name: t for t in TOPICS}
UAV_TOPICS = tuple(t.name for t in TOPICS if t.pattern[:2] == ("uav", "{k}"))


@dataclass(frozen=True)
class KeyParts:
    """A key of ours, taken apart: its run, its topic and the fields of its pattern."""

    run: str
    topic: str
    k: int | None = None
    role: str | None = None
    ident: str | None = None


def check_run(run: str) -> str:
    """A run id is one key chunk: letters, digits, '_', '-', '.' (no '/', '*', '$')."""
    if not _RUN_ID.match(run):
        raise KeyExpressionError(f"run id {run!r}: use 1-64 letters, digits, '_', '-' or '.', starting with a letter or digit")
    return run


@functools.lru_cache(maxsize=KEYS_CACHED)
def key(topic: str, run: str, k: int | None = None, role: str | None = None, ident: int | str | None = None) -> str:
    """The key of `topic` in `run`; a field left None becomes the wildcard `*` (keys repeat: results are cached)."""
    if topic not in BY_NAME:
        raise KeyExpressionError(f"unknown topic {topic!r}")
    fields = {"{k}": k if k is None else int(k), "{role}": role, "{id}": ident}
    chunks = [str(fields[c]) if c in fields and fields[c] is not None else "*" if c in fields else c
              for c in BY_NAME[topic].pattern]
    return "/".join([PREFIX, run, *chunks])


def uav(run: str, k: int, topic: str) -> str:
    if topic not in UAV_TOPICS:
        raise KeyExpressionError(f"unknown UAV topic {topic!r}")
    return key(topic, run, k=k)


def sensors(run: str, k: int) -> str:
    return key("sensors", run, k=k)


def cmd(run: str, k: int) -> str:
    return key("cmd", run, k=k)


def beacon(run: str, k: int) -> str:
    return key("beacon", run, k=k)


def learning(run: str, k: int) -> str:
    return key("learning", run, k=k)


def world_state(run: str) -> str:
    return key("state", run)


def world_status(run: str) -> str:
    return key("status", run)


def world_info(run: str) -> str:
    return key("info", run)


def stats(run: str, role: str, ident: int | str) -> str:
    return key("stats", run, role=role, ident=ident)


def alive(run: str, role: str, ident: int | str) -> str:
    return key("alive", run, role=role, ident=ident)


def all_uavs(run: str, topic: str) -> str:
    """The wildcard for one topic of every UAV, e.g. every beacon."""
    if topic not in UAV_TOPICS:
        raise KeyExpressionError(f"unknown UAV topic {topic!r}")
    return key(topic, run)


def each_uav(run: str, topic: str, n: int) -> list[str]:
    """The key of one topic of each of UAVs 1..n: what a subscription to `all_uavs` will receive."""
    return [uav(run, k, topic) for k in range(1, n + 1)]


def all_stats(run: str) -> str:
    return key("stats", run)


def all_alive(run: str, role: str | None = None) -> str:
    """Every liveliness token of the run, or of one role."""
    return key("alive", run, role=role)


def everything(run: str) -> str:
    """Everything of a run (the recorder's subscription)."""
    return f"{PREFIX}/{run}/**"


@functools.lru_cache(maxsize=KEYS_CACHED)
def published_by_agent(k: int) -> list[str]:
    """The key expressions (any run) the process carrying UAV k may put or declare a token on: UAV k's keys that
    its agent publishes, and its node's stats and liveliness (the router's access control)."""
    out = [key(t.name, "*", k=k) for t in TOPICS if t.publisher == "agent"]
    return out + [key(t.name, "*", role="agent", ident=k) for t in TOPICS if t.publisher == "node"]


def parse(key_str: str) -> KeyParts | None:
    """The parts of one of our keys, or None if it is not one (keys repeat, so results are cached)."""
    parts = key_str.split("/")
    if len(parts) < 3 or parts[0] != PREFIX:
        return None
    for topic in TOPICS:
        if len(parts) - 2 != len(topic.pattern):
            continue
        fields: dict[str, str] = {}
        for want, got in zip(topic.pattern, parts[2:]):
            if want.startswith("{"):
                fields[want] = got
            elif want != got:
                break
        else:
            k = fields.get("{k}")
            if k is not None and not k.isdigit():
                continue
            return KeyParts(parts[1], topic.name, int(k) if k is not None else None, fields.get("{role}"),
                            fields.get("{id}"))
    return None


def parse_uav(key_str: str) -> tuple[str, int, str] | None:
    """(run, k, topic) of a UAV key, or None if it is not one."""
    p = parse(key_str)
    return (p.run, p.k, p.topic) if p is not None and p.k is not None else None


def uav_of(key_str: str) -> int:
    """The UAV id of a key known to be a UAV key (delivered by a subscription to UAV keys)."""
    parsed = parse_uav(key_str)
    if parsed is None:
        raise KeyExpressionError(f"{key_str} is not a UAV key")
    return parsed[1]


def parse_alive(key_str: str) -> tuple[str, str, str] | None:
    """(run, role, id) of a liveliness key, or None."""
    p = parse(key_str)
    if p is None or p.topic != "alive" or p.role is None or p.ident is None:     # the alive pattern has both
        return None
    return p.run, p.role, p.ident


def alive_uav(key_str: str, n: int) -> int | None:
    """The UAV id (1..n) an agent's liveliness key names, or None for any other key."""
    parsed = parse_alive(key_str)
    if parsed is None or parsed[1] != "agent" or not parsed[2].isdigit() or not 1 <= int(parsed[2]) <= n:
        return None
    return int(parsed[2])


@functools.lru_cache(maxsize=KEYS_CACHED)
def sender_of(key_str: str) -> str | None:
    """The only sender allowed to publish on `key_str`: "world", "agent-K", or the node a stats key names
    ("world" for the world, else "ROLE-ID"); None for keys that are not ours or carry no messages."""
    p = parse(key_str)
    if p is None or BY_NAME[p.topic].message is None:
        return None
    publisher = BY_NAME[p.topic].publisher
    if publisher == "agent":
        return f"agent-{p.k}"
    if publisher == "node":
        return "world" if p.role == "world" else f"{p.role}-{p.ident}"
    return publisher


def message_type_name(key_str: str) -> str | None:
    """The name of the message type published on `key_str` (common.messages: `TYPE`), or None."""
    p = parse(key_str)
    return BY_NAME[p.topic].message if p is not None else None


def with_run(key_str: str, run: str) -> str:
    """The same key in another run (what `prl replay` publishes on)."""
    if parse(key_str) is None:
        raise KeyExpressionError(f"{key_str!r}: not a key of ours")
    parts = key_str.split("/")
    return "/".join([parts[0], check_run(run), *parts[2:]])


def parse_uav_ids(text: str, n: int, flag: str = "--uav") -> list[int]:
    """UAV ids from `K`, `A-B` and comma lists of them (`1,4,7-9`), sorted, each 1..n (KeyExpressionError if not)."""
    ids: set[int] = set()
    for part in (p.strip() for p in text.split(",")):
        try:
            low, dash, high = part.partition("-")
            first, last = int(low), int(high if dash else low)
        except ValueError:
            raise KeyExpressionError(f"{flag} {text}: expected UAV ids like 3, 1-100 or 1,4,7-9") from None
        if first > last or first < 1 or last > n:
            raise KeyExpressionError(f"{flag} {text}: {part} is not within the scenario's UAVs 1..{n}")
        ids.update(range(first, last + 1))
    return sorted(ids)


def identity_of(uavs: list[int]) -> str:
    """The secure profile's identity (certificate name and login) of an agent process hosting `uavs`: `agent-K`
    for one UAV, `host-SPEC` for more (SPEC: their ids as ranges joined by '_', e.g. host-1-100, host-1_4_7-9)."""
    if len(uavs) == 1:
        return f"agent-{uavs[0]}"
    return "host-" + uav_spec(uavs).replace(",", "_")


def uavs_of_identity(name: str, n: int) -> list[int] | None:
    """The UAVs an identity may publish for (`identity_of` read back exactly: `agent-1-3` or `host-5` are nobody's),
    or None if it is not an agent process's."""
    for prefix in ("agent-", "host-"):
        if name.startswith(prefix):
            try:
                uavs = parse_uav_ids(name[len(prefix):].replace("_", ","), n, "identity")
            except KeyExpressionError:
                return None
            return uavs if identity_of(uavs) == name else None
    return None


def uav_spec(uavs: list[int]) -> str:
    """`--uav` for these ids: ranges where they run consecutively (1-100, 1,4,7-9)."""
    parts, start = [], 0
    for i in range(1, len(uavs) + 1):
        if i == len(uavs) or uavs[i] != uavs[i - 1] + 1:
            first, last = uavs[start], uavs[i - 1]
            parts.append(str(first) if first == last else f"{first}-{last}")
            start = i
    return ",".join(parts)
