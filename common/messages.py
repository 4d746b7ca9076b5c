"""The messages nodes exchange, each declared once: a dataclass whose every field is one line,
`name: type = wire(SPEC, doc, unit)`, where SPEC (`common.contract.Spec`) says its kind, shape and range.

The codec that checks every received message, the encoder and the JSON schema the recorder writes to MCAP are
compiled from these declarations (`common.codec`); so is the table `prl messages` prints. Every message carries
the header of `Message` and the schema version `v`; `decode` refuses anything that does not fit the run's
`Limits` with one error, `MessageError`, naming the field and the value.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from dataclasses import dataclass, fields
from typing import Any, ClassVar

import numpy as np

from common import codec
from common.codec import HEADER, encoded_once
from common.contract import (
    FINITE,
    INT,
    MODE,
    NONNEG,
    PHASE,
    POS,
    READABLE_VERSIONS,
    VERSION,
    VERSION_SPEC,
    Limits,
    MessageError,
    Spec,
    wire,
)

__all__ = ["HEADER", "MESSAGE_TYPES", "VERSION", "Beacon", "Command", "Learning", "Limits", "Message", "MessageError",
           "NodeStats", "Sensors", "Spec", "Status", "WorldState", "encoded_once", "sent_counting_itself",
           "tracked_sets", "upgrade", "wire"]


@dataclass(frozen=True)
class Message:
    """Base of every message: the header fields, and encode/decode through the compiled codec."""

    run: str = wire(Spec("str"), "run id the message belongs to")
    sender: str = wire(Spec("str"), "the publishing node: world, agent-K, recorder, supervisor")
    step: int = wire(INT, "decision cycle")
    seq: int = wire(INT, "per-publisher, per-key sequence number, from 0")
    sim_time: float = wire(NONNEG, "simulated time since the run's start", "s")
    wall_time: float = wire(NONNEG, "the sender's clock when it published", "Unix s")

    TYPE: ClassVar[str] = ""

    @classmethod
    @functools.cache
    def specs(cls) -> dict[str, Spec]:
        """Every field's spec, `v` and the header first (built once per class from the declarations)."""
        return {"v": VERSION_SPEC, **{f.name: f.metadata["spec"] for f in fields(cls)}}

    @classmethod
    @functools.cache
    def own_specs(cls) -> dict[str, Spec]:
        """The specs of the fields this message type adds to the header."""
        header = {f.name for f in fields(Message)}
        return {name: spec for name, spec in cls.specs().items() if name != "v" and name not in header}

    @classmethod
    @functools.cache
    def field_names(cls) -> tuple[str, ...]:
        return tuple(f.name for f in fields(cls))

    def to_dict(self) -> dict[str, Any]:
        """Plain Python values (lists, not arrays), the form sent as msgpack and recorded as JSON."""
        return {"v": VERSION, **{name: codec.plain(getattr(self, name)) for name in self.field_names()}}

    def encode(self) -> bytes:
        return codec.encode_map(self.to_dict())

    @classmethod
    def encode_row(cls, header: tuple[str, str, int, int, float, float], values: Sequence[Any]) -> bytes:
        """`encode`'s bytes from a header and the message's own fields as a row in their declared order
        (`own_specs()`), plain values: no message object, for the world's thousand sensor messages a phase."""
        return codec.encode_row(cls, header, values)

    @classmethod
    def decode(cls, payload: bytes, limits: Limits) -> Any:
        """Strictly decode a msgpack payload; raises MessageError naming the field and value that do not fit."""
        return codec.message_of(cls, codec.checked(cls, payload, limits), limits)

    @classmethod
    def wire(cls, payload: bytes, limits: Limits) -> Any:
        """The payload decoded and fully checked, as the codec's struct (plain lists, no arrays): for nodes that
        read a few fields of many messages (the recorder writes the content as sent)."""
        return codec.checked(cls, payload, limits)

    @classmethod
    def of_wire(cls, struct: Any, limits: Limits) -> Any:
        """The message of a struct `wire` checked, its array fields as numpy arrays."""
        return codec.message_of(cls, struct, limits)

    @classmethod
    def json_schema(cls) -> dict[str, Any]:
        """The JSON schema of this message as the recorder writes it (JSON encoding of `to_dict`)."""
        return codec.json_schema(cls)


@dataclass(frozen=True)
class Sensors(Message):
    """world -> agent k: what UAV k senses at the start of a phase (the agent's Observation): the peers and
    targets within its sensing range, by index (id - 1), ascending."""

    phase: str = wire(PHASE, "the phase of the cycle this observation opens")
    mode: str = wire(MODE, "training, or the greedy test phase")
    episode: int = wire(INT, "placement count: it changes when the world re-randomises")
    own_pos: np.ndarray = wire(POS, "UAV k's position", "arena units")
    uav_ids: np.ndarray = wire(Spec("int", ("n",), 0, "N-1", increasing=True), "sensed peers by index (never k)")
    uav_pos: np.ndarray = wire(Spec("float", ("n", 2), 0.0, "arena"), "their positions", "arena units")
    target_ids: np.ndarray = wire(Spec("int", ("t",), 0, "T-1", increasing=True), "sensed targets by index")
    target_pos: np.ndarray = wire(Spec("float", ("t", 2), 0.0, "arena"), "their positions", "arena units")
    target_values: np.ndarray = wire(Spec("float", ("t",), lo=0.0), "their values V_n")
    absent: np.ndarray = wire(Spec("int", ("a",), 0, "N-1", increasing=True),
                              "UAVs (by index) whose agents take no part in this cycle (lockstep does not wait for "
                              "them); usually none")

    TYPE = "Sensors"


@dataclass(frozen=True)
class Command(Message):
    """agent k -> world: the move destination (phase move) or the target to align with (phase align)."""

    phase: str = wire(PHASE, "the phase this command answers")
    destination: np.ndarray = wire(POS, "where to fly (used in the move phase)", "arena units")
    aim: int = wire(Spec("int", lo=-1, hi="T-1"), "target index to align the camera with (align phase); -1: none")

    TYPE = "Command"


@dataclass(frozen=True)
class Beacon(Message):
    """agent k -> peers: its pose, aligned target and tracked targets after the align phase."""

    pos: np.ndarray = wire(POS, "UAV k's position", "arena units")
    aim: int = wire(Spec("int", lo=-1, hi="T-1"), "the target index its camera is aligned with; -1: none sensed")
    tracked: np.ndarray = wire(Spec("int", ("t",), 0, "T-1", increasing=True), "the targets its camera holds")

    TYPE = "Beacon"


@dataclass(frozen=True)
class Learning(Message):
    """agent k -> anyone: its reward, exploration and both rule bases after a cycle (for plots)."""

    mode: str = wire(MODE, "training, or the greedy test phase")
    reward: float = wire(NONNEG, "the cycle's common reward, computed by the agent from its beacons")
    epsilon: float = wire(Spec("float", lo=0.0, hi=1.0), "the exploration probability it acted with")
    q_sensor: np.ndarray = wire(Spec("float", (4,)), "sensor-allocation rule base's q1..q4")
    q_motion: np.ndarray = wire(Spec("float", (4,)), "motion rule base's q1..q4")
    td_sensor: float = wire(FINITE, "the sensor learner's last TD error")
    td_motion: float = wire(FINITE, "the motion learner's last TD error")

    TYPE = "Learning"


@dataclass(frozen=True)
class WorldState(Message):
    """world -> anyone: ground truth after a cycle (the recorder and viewers; agents never read it)."""

    mode: str = wire(MODE, "training, or the greedy test phase")
    episode: int = wire(INT, "placement count")
    uav_pos: np.ndarray = wire(Spec("float", ("N", 2), 0.0, "arena"), "every UAV's position", "arena units")
    target_pos: np.ndarray = wire(Spec("float", ("T", 2), 0.0, "arena"), "every target's position", "arena units")
    target_values: np.ndarray = wire(Spec("float", ("T",), lo=0.0), "every target's value V_n")
    aims: np.ndarray = wire(Spec("int", ("N",), lo=-1, hi="T-1"), "each camera's target index; -1: no aim yet")
    tracked_uavs: np.ndarray = wire(Spec("int", ("p",), 0, "N-1"), "camera-target pairs: the UAV of each (index), "
                                    "pairs in (UAV, target) order")
    tracked_targets: np.ndarray = wire(Spec("int", ("p",), 0, "T-1"), "camera-target pairs: the target each camera "
                                       "holds (index)")
    rewards: np.ndarray = wire(Spec("float", ("N",), lo=0.0), "each UAV's ground-truth reward (true M_n)")
    live: np.ndarray = wire(Spec("bool", ("N",)), "the UAV's agent took part in the cycle")

    TYPE = "WorldState"

    def tracked(self) -> np.ndarray:
        """Which targets each camera holds, (N, T) booleans, from the pairs."""
        return tracked_sets(self.tracked_uavs, self.tracked_targets, len(self.uav_pos), len(self.target_pos))


def tracked_sets(uavs: Any, targets: Any, n_uavs: int, n_targets: int) -> np.ndarray:
    """A WorldState's camera-target pairs (index lists, or arrays) as (N, T) booleans."""
    out = np.zeros((n_uavs, n_targets), dtype=bool)
    out[np.asarray(uavs, dtype=np.int64), np.asarray(targets, dtype=np.int64)] = True
    return out


@dataclass(frozen=True)
class Status(Message):
    """world -> agents, supervisor: where the mission is, and which scenario it runs."""

    state: str = wire(Spec("str", choices=("waiting", "running", "done")), "where the mission is")
    clock: str = wire(Spec("str", choices=("lockstep", "async")), "the world's clock")
    train_steps: int = wire(INT, "training cycles of the mission")
    test_steps: int = wire(INT, "greedy test cycles after training")
    start_time: float = wire(NONNEG, "when the world started: log time = start_time + sim_time", "Unix s")
    step_s: float = wire(Spec("float", lo=0.0), "simulated time per cycle", "s")
    fingerprint: str = wire(Spec("str"), "the world's resolved scenario (Scenario.fingerprint); others must match it")

    TYPE = "Status"


@dataclass(frozen=True)
class NodeStats(Message):
    """every node -> anyone, about once a second: health and counters."""

    role: str = wire(Spec("str"), "world, agent, recorder or supervisor")
    state: str = wire(Spec("str"), "what the node is doing (e.g. train, test, recording, draining, write error ...)")
    msgs_in: int = wire(INT, "valid messages received (the recorder: recorded)")
    msgs_out: int = wire(INT, "messages published")
    dropped: int = wire(INT, "received messages dropped as invalid")
    link_lost: int = wire(INT, "messages the scenario's [link] model dropped on receipt")
    steps_per_s: float = wire(NONNEG, "cycles per wall second over the last interval", "1/s")
    reward: float = wire(FINITE, "the node's latest or mean reward")
    sent: dict[str, int] = wire(Spec("counts"), "messages published per key before this one")
    policy_errors: int = wire(INT, "an agent's decisions its policy failed (raised, or chose an action outside the "
                                   "mask): the UAV held still or aimed at nothing")

    TYPE = "NodeStats"


def sent_counting_itself(sent: dict[str, int], stats_key: str) -> dict[str, int]:
    """A NodeStats' `sent` (counted before it) with the stats message itself counted on its key, `stats_key`."""
    out = {str(k): int(v) for k, v in sent.items()}
    out[stats_key] = out.get(stats_key, 0) + 1
    return out


MESSAGE_TYPES: tuple[type[Message], ...] = (Sensors, Command, Beacon, Learning, WorldState, Status, NodeStats)


def upgrade(type_name: str, content: dict[str, Any]) -> dict[str, Any]:
    """A recorded message's content (JSON) in this schema version: v4's Sensors said who took part in the cycle
    as N booleans per message (`team`, N * N booleans a phase); v5 lists who did not (`absent`); v6's NodeStats
    count policy errors (none before: only the fuzzy learner flew). Nothing else changed. Raises MessageError for a
    version this code cannot read."""
    version = content.get("v")
    if version == VERSION:
        return content
    if version not in READABLE_VERSIONS:
        raise MessageError(f"{type_name}: schema version {version!r} cannot be read (this code reads "
                           f"{', '.join(map(str, READABLE_VERSIONS))})")
    out = {**content, "v": VERSION}
    if type_name == "NodeStats":
        out.setdefault("policy_errors", 0)
    if type_name == "Sensors" and version == 4:
        team = out.pop("team", None)
        if not isinstance(team, list):
            raise MessageError("Sensors: a v4 message without its team list cannot be read")
        out["absent"] = [i for i, taking_part in enumerate(team) if not taking_part]
    return out
