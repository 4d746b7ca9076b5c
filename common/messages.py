"""The messages nodes exchange, each declared once: a dataclass whose every field is one line,
`name: type = wire(SPEC, doc, unit)`, where SPEC (`common.contract.Spec`) says its kind, shape and range.

A process's messages about its UAVs go as bundles: one message per process, kind and step, one row per UAV (its
id, then the fields of that UAV's own message: `SensorsBundle` rows are `Sensors` without the header). A bundle is
declared once like any message, from its row type (`rows_of`); `unbundle` reads it back as the UAVs' own messages.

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

import msgspec
import numpy as np

from common import codec
from common.codec import HEADER, encoded_once, plain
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
    rows_of,
    wire,
)

__all__ = ["BUNDLE_TYPES", "HEADER", "MESSAGE_TYPES", "VERSION", "Beacon", "BeaconBundle", "Bundle", "Command",
           "CommandBundle", "Learning", "LearningBundle", "Limits", "Message", "MessageError", "NodeStats", "Sensors",
           "SensorsBundle", "Spec", "Status", "WorldState", "encoded_once", "row_message", "sent_counting_itself",
           "tracked_sets", "unbundle", "upgrade", "wire"]


@dataclass(frozen=True)
class Message:
    """Base of every message: the header fields, and encode/decode through the compiled codec."""

    run: str = wire(Spec("str"), "run id the message belongs to")
    sender: str = wire(Spec("str"), "the publishing node: world, an agent process (agent-K, host-SPEC), recorder, "
                                    "supervisor")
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
class Bundle(Message):
    """Base of a bundle: the messages of one kind and step a process sends about its UAVs (`ROW` each), one row
    per UAV in increasing id order; every row is checked as strictly as the UAV's own message would be."""

    ROW: ClassVar[type[Message]]

    @classmethod
    def row(cls, k: int, values: Sequence[Any]) -> Any:
        """UAV k's row to encode, from its own fields as plain values in their declared order (`ROW.own_specs`)."""
        return codec.row_out(cls)(k, *values)


@dataclass(frozen=True)
class SensorsBundle(Bundle):
    """world -> an agent process: what each of its UAVs senses at the start of a phase (a `Sensors` row each)."""

    rows: list = wire(rows_of(Sensors.own_specs()), "one Sensors per UAV of the process that takes part")

    TYPE = "SensorsBundle"
    ROW = Sensors


@dataclass(frozen=True)
class CommandBundle(Bundle):
    """an agent process -> world: its UAVs' commands of one phase (a `Command` row each)."""

    rows: list = wire(rows_of(Command.own_specs()), "one Command per UAV that decided this phase")

    TYPE = "CommandBundle"
    ROW = Command


@dataclass(frozen=True)
class BeaconBundle(Bundle):
    """an agent process -> peers: its UAVs' beacons after the align phase (a `Beacon` row each)."""

    rows: list = wire(rows_of(Beacon.own_specs()), "one Beacon per UAV that aligned")

    TYPE = "BeaconBundle"
    ROW = Beacon


@dataclass(frozen=True)
class LearningBundle(Bundle):
    """an agent process -> anyone: its UAVs' learning after a cycle (a `Learning` row each; for plots)."""

    rows: list = wire(rows_of(Learning.own_specs()), "one Learning per UAV that finished the cycle")

    TYPE = "LearningBundle"
    ROW = Learning


def unbundle(cls: type[Bundle], bundle: Any, limits: Limits) -> list[Message]:
    """A checked bundle (struct or object) as its UAVs' own messages (`row_message` each)."""
    return [row_message(cls.ROW, bundle, row, limits) for row in bundle.rows]


def row_message(cls: type[Message], bundle: Any, row: Any, limits: Limits) -> Any:
    """One checked row of a bundle as its UAV's own message of type `cls` (the bundle's row type), array fields as
    numpy arrays: the bundle's header, the row's fields, and the sender the UAV's own agent would have (the world's
    sensors stay the world's)."""
    fields = plain(row) if not isinstance(row, dict) else dict(row)
    k = fields.pop("uav")
    header = {"run": bundle.run, "sender": bundle.sender if cls is Sensors else f"agent-{k}",
              "step": bundle.step, "seq": bundle.seq, "sim_time": bundle.sim_time, "wall_time": bundle.wall_time}
    struct: Any = msgspec.convert({"v": VERSION, **header, **fields}, codec.wire_struct(cls, limits))
    return codec.message_of(cls, struct, limits)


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


UAV_COUNTERS = {
    "mode": Spec("str", choices=("train", "test"), doc="the phase the UAV is in"),
    "cycles": Spec("int", lo=0, doc="training cycles it finished"),
    "last_step": Spec("int", lo=-1, doc="the newest cycle it sensed (-1: none yet)"),
    "steps_per_s": Spec("float", lo=0.0, doc="its cycles per wall second over the last interval", unit="1/s"),
    "reward": Spec("float", doc="its latest reward"),
    "link_lost": Spec("int", lo=0, doc="messages its [link] model dropped on receipt"),
    "policy_errors": Spec("int", lo=0, doc="decisions its policy failed (it held still or aimed at nothing)"),
}
"""What a NodeStats says of each UAV an agent process hosts."""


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
    uavs: list = wire(rows_of(UAV_COUNTERS), "an agent process's counters per UAV it hosts; none for other nodes")

    TYPE = "NodeStats"


def sent_counting_itself(sent: dict[str, int], stats_key: str) -> dict[str, int]:
    """A NodeStats' `sent` (counted before it) with the stats message itself counted on its key, `stats_key`."""
    out = {str(k): int(v) for k, v in sent.items()}
    out[stats_key] = out.get(stats_key, 0) + 1
    return out


BUNDLE_TYPES: tuple[type[Bundle], ...] = (SensorsBundle, CommandBundle, BeaconBundle, LearningBundle)
MESSAGE_TYPES: tuple[type[Message], ...] = (*BUNDLE_TYPES, WorldState, Status, NodeStats)
"""What goes on the wire (and into recordings); the bundles' row types, Sensors, Command, Beacon and Learning, are
what each row means."""


def upgrade(type_name: str, content: dict[str, Any], uavs: tuple[int, ...] = ()) -> dict[str, Any]:
    """A recorded message's content (JSON) in this schema version, `type_name` the type its key carries now and
    `uavs` the UAVs the key names. v4's Sensors said who took part in the cycle as N booleans per message (`team`,
    N * N booleans a phase); v5 lists who did not (`absent`); v6's NodeStats count policy errors (none before: only
    the fuzzy learner flew); v7 sends a process's UAV messages as bundles (before, one message per UAV: it reads as
    a bundle of that one row) and its NodeStats count per UAV. Raises MessageError for a version this code cannot
    read."""
    version = content.get("v")
    if version == VERSION:
        return content
    if version not in READABLE_VERSIONS:
        raise MessageError(f"{type_name}: schema version {version!r} cannot be read (this code reads "
                           f"{', '.join(map(str, READABLE_VERSIONS))})")
    out = {**content, "v": VERSION}
    if type_name == "NodeStats":
        out.setdefault("policy_errors", 0)
        out.setdefault("uavs", [])
    if type_name == "SensorsBundle" and version == 4:
        team = out.pop("team", None)
        if not isinstance(team, list):
            raise MessageError("Sensors: a v4 message without its team list cannot be read")
        out["absent"] = [i for i, taking_part in enumerate(team) if not taking_part]
    bundle = next((cls for cls in BUNDLE_TYPES if cls.TYPE == type_name), None)
    if bundle is not None:
        if len(uavs) != 1:
            raise MessageError(f"{type_name}: a v{version} message names one UAV, its key {len(uavs)}")
        out = {**{name: out[name] for name in ("v", *HEADER) if name in out}, "rows": [
            {"uav": uavs[0], **{name: out[name] for name in bundle.ROW.own_specs() if name in out}}]}
    return out
