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
from collections.abc import Sequence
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
    publisher: str          # "world", "agent" (the process of the key's UAVs), "node" (the node the key names)
    doc: str


TOPICS: tuple[Topic, ...] = (
    Topic("sensors", ("uav", "{uavs}", "sensors"), "SensorsBundle", "world", "what each UAV senses, per phase"),
    Topic("cmd", ("uav", "{uavs}", "cmd"), "CommandBundle", "agent", "each UAV's move destination or camera target"),
    Topic("beacon", ("uav", "{uavs}", "beacon"), "BeaconBundle", "agent",
          "each UAV's pose, aim and tracked targets, to peers"),
    Topic("learning", ("uav", "{uavs}", "learning"), "LearningBundle", "agent", "each UAV's reward, epsilon, q-values"),
    Topic("state", ("world", "state"), "WorldState", "world", "ground truth after each cycle"),
    Topic("status", ("world", "status"), "Status", "world", "where the mission is, and its scenario fingerprint"),
    Topic("info", ("world", "info"), None, "world", "queryable: the scenario (JSON), for joiners and recorders"),
    Topic("stats", ("stats", "{role}", "{id}"), "NodeStats", "node", "every node's counters, about once a second"),
    Topic("alive", ("alive", "{role}", "{id}"), None, "node", "every node's liveliness token"),
)
BY_NAME = {t.name: t for t in TOPICS}
UAV_TOPICS = tuple(t.name for t in TOPICS if t.pattern[:2] == ("uav", "{uavs}"))


@dataclass(frozen=True)
class KeyParts:
    """A key of ours, taken apart: its run, its topic and the fields of its pattern."""

    run: str
    topic: str
    uavs: tuple[int, ...] = ()        # the UAVs a `{uavs}` chunk names
    role: str | None = None
    ident: str | None = None


def check_run(run: str) -> str:
    """A run id is one key chunk: letters, digits, '_', '-', '.' (no '/', '*', '$')."""
    if not _RUN_ID.match(run):
        raise KeyExpressionError(f"run id {run!r}: use 1-64 letters, digits, '_', '-' or '.', starting with a letter or digit")
    return run


@functools.lru_cache(maxsize=KEYS_CACHED)
def key(topic: str, run: str, uavs: str | None = None, role: str | None = None, ident: int | str | None = None) -> str:
    """The key of `topic` in `run` (`uavs` a chunk, `chunk_of`); a field left None becomes the wildcard `*` (keys
    repeat: results are cached)."""
    if topic not in BY_NAME:
        raise KeyExpressionError(f"unknown topic {topic!r}")
    fields = {"{uavs}": uavs, "{role}": role, "{id}": ident}
    chunks = [str(fields[c]) if c in fields and fields[c] is not None else "*" if c in fields else c
              for c in BY_NAME[topic].pattern]
    return "/".join([PREFIX, run, *chunks])


UavIds = int | Sequence[int]
"""One UAV id, or the ids an agent process carries (sorted)."""


def chunk_of(uavs: UavIds) -> str:
    """The key chunk naming these UAVs: `3`, `1-500`, `1_4_7-9` (`uav_spec` with `_` for `,`)."""
    return str(int(uavs)) if isinstance(uavs, int) else _chunk(tuple(uavs))


@functools.lru_cache(maxsize=KEYS_CACHED)
def _chunk(uavs: tuple[int, ...]) -> str:
    return uav_spec(list(uavs)).replace(",", "_")


@functools.lru_cache(maxsize=KEYS_CACHED)
def uavs_of_chunk(chunk: str) -> tuple[int, ...] | None:
    """The UAV ids a key chunk names (`chunk_of` read back exactly, so each set of UAVs has one chunk), or None."""
    ids: list[int] = []
    for part in chunk.split("_"):
        low, dash, high = part.partition("-")
        if not low.isdigit() or (dash and not high.isdigit()):
            return None
        first, last = int(low), int(high if dash else low)
        if first < 1 or first > last or last > KEYS_CACHED:      # no team is larger
            return None
        ids.extend(range(first, last + 1))
    uavs = tuple(ids)
    return uavs if all(a < b for a, b in zip(uavs, uavs[1:])) and _chunk(uavs) == chunk else None


def uav(run: str, uavs: UavIds, topic: str) -> str:
    if topic not in UAV_TOPICS:
        raise KeyExpressionError(f"unknown UAV topic {topic!r}")
    return key(topic, run, uavs=chunk_of(uavs))


def sensors(run: str, uavs: UavIds) -> str:
    return uav(run, uavs, "sensors")


def cmd(run: str, uavs: UavIds) -> str:
    return uav(run, uavs, "cmd")


def beacon(run: str, uavs: UavIds) -> str:
    return uav(run, uavs, "beacon")


def learning(run: str, uavs: UavIds) -> str:
    return uav(run, uavs, "learning")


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
    """The wildcard for one topic of every agent process, e.g. every beacon."""
    if topic not in UAV_TOPICS:
        raise KeyExpressionError(f"unknown UAV topic {topic!r}")
    return key(topic, run)


def host_stats(run: str, uavs: UavIds) -> str:
    """The NodeStats key of the agent process carrying `uavs`."""
    return key("stats", run, role="host", ident=chunk_of(uavs))


def host_alive(run: str, uavs: UavIds) -> str:
    """The liveliness token of the agent process carrying `uavs` (the world sends it their sensors)."""
    return key("alive", run, role="host", ident=chunk_of(uavs))


def all_stats(run: str) -> str:
    return key("stats", run)


def all_alive(run: str, role: str | None = None) -> str:
    """Every liveliness token of the run, or of one role."""
    return key("alive", run, role=role)


def everything(run: str) -> str:
    """Everything of a run (the recorder's subscription)."""
    return f"{PREFIX}/{run}/**"


def published_by_agent(uavs: Sequence[int]) -> list[str]:
    """The key expressions (any run) the process carrying `uavs` may put or declare a token on (the router's
    access control): its bundles, its stats and host token, and each of its UAVs' liveliness token."""
    chunk = chunk_of(uavs)
    out = [key(t.name, "*", uavs=chunk) for t in TOPICS if t.publisher == "agent"]
    out += [key(t.name, "*", role="host", ident=chunk) for t in TOPICS if t.publisher == "node"]
    return out + [key("alive", "*", role="agent", ident=k) for k in uavs]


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
            chunk = fields.get("{uavs}")
            uavs = uavs_of_chunk(chunk) if chunk is not None else ()
            if uavs is None:
                continue
            return KeyParts(parts[1], topic.name, uavs, fields.get("{role}"), fields.get("{id}"))
    return None


def parse_uav(key_str: str) -> tuple[str, tuple[int, ...], str] | None:
    """(run, UAV ids, topic) of a UAV key, or None if it is not one."""
    p = parse(key_str)
    return (p.run, p.uavs, p.topic) if p is not None and p.uavs else None


def parse_alive(key_str: str) -> tuple[str, str, str] | None:
    """(run, role, id) of a liveliness key, or None."""
    p = parse(key_str)
    if p is None or p.topic != "alive" or p.role is None or p.ident is None:     # the alive pattern has both
        return None
    return p.run, p.role, p.ident


def alive_uav(key_str: str, n: int) -> int | None:
    """The UAV id (1..n) a hosted UAV's liveliness key names, or None for any other key."""
    parsed = parse_alive(key_str)
    if parsed is None or parsed[1] != "agent" or not parsed[2].isdigit() or not 1 <= int(parsed[2]) <= n:
        return None
    return int(parsed[2])


def alive_host(key_str: str, n: int) -> tuple[int, ...] | None:
    """The UAVs (within 1..n) an agent process's liveliness key names, or None for any other key."""
    parsed = parse_alive(key_str)
    uavs = uavs_of_chunk(parsed[2]) if parsed is not None and parsed[1] == "host" else None
    return uavs if uavs and uavs[-1] <= n else None


@functools.lru_cache(maxsize=KEYS_CACHED)
def sender_of(key_str: str) -> str | None:
    """The only sender allowed to publish on `key_str`: "world"; an agent process's identity (`identity_of` its
    UAVs: "agent-K" for one, "host-SPEC" for more) on its bundles and stats; else the node a stats key names
    ("ROLE-ID"). None for keys that are not ours or carry no messages."""
    p = parse(key_str)
    if p is None or BY_NAME[p.topic].message is None:
        return None
    publisher = BY_NAME[p.topic].publisher
    if publisher == "agent":
        return identity_of(list(p.uavs))
    if publisher == "node":
        if p.role == "host":
            uavs = uavs_of_chunk(p.ident or "")
            return identity_of(list(uavs)) if uavs else None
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
