"""The messages nodes exchange: msgpack maps defined once here, with strict decoding and JSON schemas.

Every message carries a header: schema version `v`, `run`, `sender`, `step` (cycle), `seq`
(per-publisher sequence number, from 0), `sim_time` (simulated seconds since the run's start) and
`wall_time` (the sender's clock, Unix seconds). `decode` checks every field's type, shape and range
against the run's `Limits` and raises `MessageError` for anything else; the same field specs
generate the JSON schema the recorder writes to MCAP.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from dataclasses import dataclass, fields
from typing import Any, ClassVar

import msgpack
import numpy as np

from common.errors import PrlError

VERSION = 3
MAX_MESSAGE_BYTES = 1 << 20
MAX_KEY_LEN = 256


class MessageError(PrlError):
    """A message that is malformed, truncated, of another version or out of range."""


@dataclass(frozen=True)
class Limits:
    """What a run's messages must fit: team size, target count and arena side."""

    n_uavs: int
    n_targets: int
    arena_side: float

    @classmethod
    def of(cls, scenario: Any) -> Limits:
        w = scenario.world
        return cls(w.n_uavs, w.n_targets, w.arena_side)


# ---- field specs ------------------------------------------------------------------------------

@dataclass(frozen=True)
class Spec:
    """How one field is typed, shaped and bounded.

    `shape` entries: an int, "N" (UAVs) or "T" (targets), or a variable length "n" (at most N) or "t"
    (at most T) that every field of the message using the same letter must share.
    """

    kind: str                       # "int", "float", "bool", "str", "counts" (map str -> int)
    shape: tuple[int | str, ...] = ()
    lo: float | str | None = None   # a number, or a name Limits resolves: "arena", "T-1", "N-1"
    hi: float | str | None = None
    choices: tuple[str, ...] = ()
    increasing: bool = False        # a list of ids: strictly increasing (so no id twice)

    def bounds(self, limits: Limits) -> tuple[float | None, float | None]:
        resolve = {"arena": limits.arena_side, "T-1": limits.n_targets - 1, "N-1": limits.n_uavs - 1}
        lo = resolve.get(self.lo, self.lo) if isinstance(self.lo, str) else self.lo
        hi = resolve.get(self.hi, self.hi) if isinstance(self.hi, str) else self.hi
        return lo, hi

    def dims(self, limits: Limits, lengths: dict[str, int]) -> tuple[int, ...]:
        """The exact shape, with variable lengths taken from `lengths` (letter -> length)."""
        fixed = {"N": limits.n_uavs, "T": limits.n_targets}
        return tuple(fixed[d] if d in fixed else lengths[d] if isinstance(d, str) else int(d) for d in self.shape)


VARIABLE = {"n": "N", "t": "T"}
"""Variable length letters and the fixed size that bounds them."""


INT = Spec("int", lo=0)
POS = Spec("float", (2,), lo=0.0, hi="arena")
FINITE = Spec("float")
NONNEG = Spec("float", lo=0.0)
PHASE = Spec("str", choices=("move", "align"))
MODE = Spec("str", choices=("train", "test"))

HEADER: dict[str, Spec] = {
    "v": Spec("int", lo=VERSION, hi=VERSION), "run": Spec("str"), "sender": Spec("str"),
    "step": INT, "seq": INT, "sim_time": NONNEG, "wall_time": NONNEG,
}


@dataclass(frozen=True)
class Message:
    """Base of every message: the header fields and generic encode/decode."""

    run: str
    sender: str
    step: int
    seq: int
    sim_time: float
    wall_time: float

    SPECS: ClassVar[dict[str, Spec]] = {}
    TYPE: ClassVar[str] = ""

    @classmethod
    @functools.cache
    def specs(cls) -> dict[str, Spec]:
        """Every field's spec, header first (built once per class)."""
        return {**HEADER, **cls.SPECS}

    @classmethod
    @functools.cache
    def field_names(cls) -> tuple[str, ...]:
        return tuple(f.name for f in fields(cls))

    def to_dict(self) -> dict[str, Any]:
        """Plain Python values (lists, not arrays), the form sent as msgpack and recorded as JSON."""
        out: dict[str, Any] = {"v": VERSION}
        for name in self.field_names():
            out[name] = _plain(getattr(self, name))
        return out

    def encode(self) -> bytes:
        return msgpack.packb(self.to_dict(), use_bin_type=True)

    @classmethod
    def from_dict(cls, data: Any, limits: Limits) -> Any:
        if not isinstance(data, dict):
            raise MessageError(f"{cls.TYPE}: expected a map, got {type(data).__name__}")
        specs = cls.specs()
        if data.keys() != specs.keys():
            missing = [k for k in specs if k not in data]
            if missing:
                raise MessageError(f"{cls.TYPE}: missing field {missing[0]!r}")
            extra = next(k for k in data if k not in specs)
            raise MessageError(f"{cls.TYPE}: unknown field {str(extra)[:40]!r}")
        lengths: dict[str, int] = {}
        values = {name: check(data[name], lengths) for name, check in cls.checkers(limits).items()}
        values.pop("v")
        return cls(**values)

    @classmethod
    @functools.cache
    def checkers(cls, limits: Limits) -> dict[str, Checker]:
        """Every field's checker for a run's limits (built once per class and limits)."""
        return {name: _checker(spec, limits, f"{cls.TYPE}.{name}") for name, spec in cls.specs().items()}

    @classmethod
    def decode(cls, payload: bytes, limits: Limits) -> Any:
        """Strictly decode a msgpack payload; raises MessageError naming what is wrong."""
        return cls.from_dict(cls.unpack(payload), limits)

    @classmethod
    def unpack(cls, payload: bytes) -> Any:
        """The msgpack payload as plain Python values, not yet checked (`from_dict` checks them)."""
        if len(payload) > MAX_MESSAGE_BYTES:
            raise MessageError(f"{cls.TYPE}: {len(payload)} bytes is over the {MAX_MESSAGE_BYTES} byte limit")
        try:
            return msgpack.unpackb(payload, raw=False, strict_map_key=True)
        except (ValueError, TypeError, msgpack.ExtraData, msgpack.FormatError, msgpack.StackError) as exc:
            raise MessageError(f"{cls.TYPE}: not a msgpack map ({type(exc).__name__})") from None

    @classmethod
    def json_schema(cls) -> dict[str, Any]:
        """The JSON schema of this message as the recorder writes it (JSON encoding of `to_dict`)."""
        props = {name: _schema(spec) for name, spec in cls.specs().items()}
        return {"$schema": "https://json-schema.org/draft/2020-12/schema", "title": f"prl.{cls.TYPE}",
                "type": "object", "properties": props, "required": list(props), "additionalProperties": False}


def _plain(value: Any) -> Any:
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, (np.integer,)):
        return int(value)
    if isinstance(value, (np.floating,)):
        return float(value)
    if isinstance(value, np.bool_):
        return bool(value)
    if isinstance(value, tuple):
        return [_plain(v) for v in value]
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    return value


Checker = Callable[[Any, dict[str, int]], Any]
"""Checks one field's value (the message's variable lengths so far in the dict) and returns it as stored."""


def _checker(spec: Spec, limits: Limits, label: str) -> Checker:
    """The checker of one field, with its bounds and fixed sizes resolved once."""
    if spec.kind == "counts":
        return lambda value, lengths: _counts(value, label)
    lo, hi = spec.bounds(limits)
    if not spec.shape:
        return lambda value, lengths: _scalar(value, spec, lo, hi, label)
    if spec.kind not in _ELEMENT_TYPES:
        raise ValueError(f"{label}: unsupported array kind {spec.kind}")
    letter = spec.shape[0] if spec.shape[0] in VARIABLE else None
    bound = limits.n_uavs if VARIABLE.get(letter) == "N" else limits.n_targets
    fixed = spec.dims(limits, {letter: 0} if letter else {})
    allowed, dtype = _ELEMENT_TYPES[spec.kind], _DTYPES[spec.kind]

    def check(value: Any, lengths: dict[str, int]) -> Any:
        dims = fixed
        if letter is not None:
            n = lengths.get(letter)
            if n is None:       # the first field with this letter fixes its length for the message
                if not isinstance(value, list) or len(value) > bound:
                    got = f"length {len(value)}" if isinstance(value, list) else type(value).__name__
                    raise MessageError(f"{label}: expected a list of at most {bound}, got {got}")
                n = lengths[letter] = len(value)
            dims = (n, *fixed[1:])
        flat = _array(value, dims, label)
        array = _vector(flat, spec.kind, allowed, dtype, lo, hi, label)
        if spec.increasing and any(a >= b for a, b in zip(flat, flat[1:])):   # numbers: checked by _vector
            raise MessageError(f"{label}: ids must be strictly increasing")
        return array.reshape(dims) if len(dims) > 1 else array
    return check


def _counts(value: Any, label: str) -> dict[str, int]:
    if not isinstance(value, dict) or len(value) > 4096:
        raise MessageError(f"{label}: expected a map of counts")
    for k, v in value.items():
        if not isinstance(k, str) or len(k) > MAX_KEY_LEN or isinstance(v, bool) or not isinstance(v, int) or v < 0:
            raise MessageError(f"{label}: expected str -> non-negative int")
    return dict(value)


_ELEMENT_TYPES = {"float": frozenset((float, int)), "int": frozenset((int,)), "bool": frozenset((bool,))}
_DTYPES = {"float": np.float64, "int": np.int64, "bool": np.bool_}


def _vector(flat: list[Any], kind: str, allowed: frozenset[type], dtype: Any, lo: float | None, hi: float | None,
            label: str) -> np.ndarray:
    """Check the elements of an array field in one pass (exact types, finiteness, range)."""
    if not allowed.issuperset(map(type, flat)):
        bad = next(x for x in flat if type(x) not in allowed)
        raise MessageError(f"{label}: expected {kind} elements, got {type(bad).__name__}")
    if kind == "float" and not all(map(math.isfinite, flat)):
        raise MessageError(f"{label}: must be finite")
    if kind != "bool" and flat:
        if (lo is not None and min(flat) < lo) or (hi is not None and max(flat) > hi):
            raise MessageError(f"{label}: value out of range [{lo}, {hi}]")
    try:
        return np.array(flat, dtype=dtype)
    except OverflowError:
        raise MessageError(f"{label}: integer out of range") from None


def _array(value: Any, dims: tuple[int, ...], label: str) -> list[Any]:
    """Flatten a nested list of exactly the shape `dims`."""
    if type(value) is not list or len(value) != dims[0]:
        _wrong_length(value, dims[0], label)
    if len(dims) == 1:
        return value
    if len(dims) == 2 and all(type(item) is list and len(item) == dims[1] for item in value):
        return [x for item in value for x in item]
    out: list[Any] = []
    for item in value:
        out.extend(_array(item, dims[1:], label))
    return out


def _wrong_length(value: Any, length: int, label: str) -> None:
    got = f"length {len(value)}" if isinstance(value, list) else type(value).__name__
    raise MessageError(f"{label}: expected a list of length {length}, got {got}")


def _scalar(value: Any, spec: Spec, lo: float | None, hi: float | None, label: str) -> Any:
    kind = spec.kind
    if kind == "bool":
        if not isinstance(value, bool):
            raise MessageError(f"{label}: expected true/false, got {type(value).__name__}")
        return value
    if kind == "str":
        if not isinstance(value, str) or len(value) > MAX_KEY_LEN:
            raise MessageError(f"{label}: expected a short string")
        if spec.choices and value not in spec.choices:
            raise MessageError(f"{label}: expected one of {', '.join(spec.choices)}, got {value[:20]!r}")
        return value
    if isinstance(value, bool) or not isinstance(value, (int, float)) or (kind == "int" and not isinstance(value, int)):
        raise MessageError(f"{label}: expected {'an integer' if kind == 'int' else 'a number'}, got {type(value).__name__}")
    if kind == "float":
        value = float(value)
        if not math.isfinite(value):
            raise MessageError(f"{label}: must be finite")
    if (lo is not None and value < lo) or (hi is not None and value > hi):
        raise MessageError(f"{label}: {value!r} out of range [{lo}, {hi}]")
    return value


def _schema(spec: Spec) -> dict[str, Any]:
    if spec.kind == "counts":
        return {"type": "object", "additionalProperties": {"type": "integer", "minimum": 0}}
    item: dict[str, Any] = {"int": {"type": "integer"}, "float": {"type": "number"}, "bool": {"type": "boolean"},
                            "str": {"type": "string"}}[spec.kind].copy()
    if spec.choices:
        item["enum"] = list(spec.choices)
    if isinstance(spec.lo, (int, float)):
        item["minimum"] = spec.lo
    if isinstance(spec.hi, (int, float)):
        item["maximum"] = spec.hi
    for d in reversed(spec.shape):
        arr: dict[str, Any] = {"type": "array", "items": item}
        if isinstance(d, int):
            arr["minItems"] = arr["maxItems"] = d
        item = arr
    return item


# ---- the message types ------------------------------------------------------------------------

@dataclass(frozen=True)
class Sensors(Message):
    """world -> agent k: what UAV k senses at the start of a phase (the agent's Observation): the peers and
    targets within its sensing range, by index (id - 1), ascending."""

    phase: str
    mode: str
    episode: int
    own_pos: np.ndarray        # (2,)
    uav_ids: np.ndarray        # (n,) sensed peers (never UAV k itself)
    uav_pos: np.ndarray        # (n, 2)
    target_ids: np.ndarray     # (t,) sensed targets
    target_pos: np.ndarray     # (t, 2)
    target_values: np.ndarray  # (t,)
    team: np.ndarray           # (N,) bool: UAVs whose agents take part in this cycle (lockstep waits for them)

    TYPE = "Sensors"
    SPECS = {"phase": PHASE, "mode": MODE, "episode": INT, "own_pos": POS,
             "uav_ids": Spec("int", ("n",), 0, "N-1", increasing=True), "uav_pos": Spec("float", ("n", 2), 0.0, "arena"),
             "target_ids": Spec("int", ("t",), 0, "T-1", increasing=True),
             "target_pos": Spec("float", ("t", 2), 0.0, "arena"), "target_values": Spec("float", ("t",), lo=0.0),
             "team": Spec("bool", ("N",))}


@dataclass(frozen=True)
class Command(Message):
    """agent k -> world: the move destination (phase move) or the target to align with (phase align)."""

    phase: str
    destination: np.ndarray   # (2,) used in the move phase
    aim: int                  # target index, used in the align phase (-1 in the move phase)

    TYPE = "Command"
    SPECS = {"phase": PHASE, "destination": POS, "aim": Spec("int", lo=-1, hi="T-1")}


@dataclass(frozen=True)
class Beacon(Message):
    """agent k -> peers: its pose, aligned target (-1: none sensed) and tracked targets after the align phase."""

    pos: np.ndarray        # (2,)
    aim: int
    tracked: np.ndarray    # (t,) indices of the targets its camera holds, ascending

    TYPE = "Beacon"
    SPECS = {"pos": POS, "aim": Spec("int", lo=-1, hi="T-1"), "tracked": Spec("int", ("t",), 0, "T-1", increasing=True)}


@dataclass(frozen=True)
class Learning(Message):
    """agent k -> anyone: its reward, exploration and both rule bases after a cycle (for plots)."""

    mode: str
    reward: float
    epsilon: float
    q_sensor: np.ndarray   # (4,)
    q_motion: np.ndarray   # (4,)
    td_sensor: float
    td_motion: float

    TYPE = "Learning"
    SPECS = {"mode": MODE, "reward": NONNEG, "epsilon": Spec("float", lo=0.0, hi=1.0),
             "q_sensor": Spec("float", (4,)), "q_motion": Spec("float", (4,)), "td_sensor": FINITE,
             "td_motion": FINITE}


@dataclass(frozen=True)
class WorldState(Message):
    """world -> anyone: ground truth after a cycle (the recorder and viewers; agents never read it)."""

    mode: str
    episode: int
    uav_pos: np.ndarray       # (N, 2)
    target_pos: np.ndarray    # (T, 2)
    target_values: np.ndarray  # (T,)
    aims: np.ndarray          # (N,) -1: no aim yet
    tracked: np.ndarray       # (N, T) bool
    rewards: np.ndarray       # (N,)
    live: np.ndarray          # (N,) bool: the UAV's agent took part in the cycle

    TYPE = "WorldState"
    SPECS = {"mode": MODE, "episode": INT, "uav_pos": Spec("float", ("N", 2), 0.0, "arena"),
             "target_pos": Spec("float", ("T", 2), 0.0, "arena"), "target_values": Spec("float", ("T",), lo=0.0),
             "aims": Spec("int", ("N",), lo=-1, hi="T-1"), "tracked": Spec("bool", ("N", "T")),
             "rewards": Spec("float", ("N",), lo=0.0), "live": Spec("bool", ("N",))}


@dataclass(frozen=True)
class Status(Message):
    """world -> agents, supervisor: where the mission is."""

    state: str
    clock: str
    train_steps: int
    test_steps: int
    start_time: float          # Unix seconds when the world started: log_time = start_time + sim_time
    step_s: float
    fingerprint: str           # the world's resolved scenario (Scenario.fingerprint); others must match it

    TYPE = "Status"
    SPECS = {"state": Spec("str", choices=("waiting", "running", "done")),
             "clock": Spec("str", choices=("lockstep", "async")), "train_steps": INT, "test_steps": INT,
             "start_time": NONNEG, "step_s": Spec("float", lo=0.0), "fingerprint": Spec("str")}


@dataclass(frozen=True)
class NodeStats(Message):
    """every node -> anyone, about once a second: health and counters (`sent`: messages per key)."""

    role: str
    state: str
    msgs_in: int
    msgs_out: int
    dropped: int
    link_lost: int             # messages the scenario's link model dropped on receipt ([link] loss)
    steps_per_s: float
    reward: float
    sent: dict[str, int]

    TYPE = "NodeStats"
    SPECS = {"role": Spec("str"), "state": Spec("str"), "msgs_in": INT, "msgs_out": INT, "dropped": INT,
             "link_lost": INT, "steps_per_s": NONNEG, "reward": FINITE, "sent": Spec("counts")}


MESSAGE_TYPES: tuple[type[Message], ...] = (Sensors, Command, Beacon, Learning, WorldState, Status, NodeStats)
