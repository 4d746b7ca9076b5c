"""The messages nodes exchange: msgpack maps defined once here, with strict decoding and JSON schemas.

Each field is declared once, in its own line of its message's dataclass: `name: type = wire(SPEC, doc,
unit)`, where SPEC says its kind, shape and range. The msgpack codec, the strict checker, the JSON schema
the recorder writes to MCAP and `prl messages` are all derived from those declarations. Every message
carries the header of `Message` and the schema version `v`; `decode` checks every field's type, shape and
range against the run's `Limits` and raises `MessageError` for anything else.
"""

from __future__ import annotations

import functools
import itertools
import math
import operator
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, fields, replace
from typing import Annotated, Any, ClassVar, Literal

import msgpack
import msgspec
import numpy as np

from common.errors import PrlError

VERSION = 6
READABLE_VERSIONS = (4, 5, 6)   # recordings of these are read (v4's Sensors carried the team as N booleans; v6's
                                # NodeStats count policy errors)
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

    `shape` entries: an int, "N" (UAVs) or "T" (targets), or a variable length "n" or "a" (at most N), "t" (at
    most T) or "p" (at most N * T: UAV-target pairs) that every field of the message using the same letter must
    share.
    """

    kind: str                       # "int", "float", "bool", "str", "counts" (map str -> int)
    shape: tuple[int | str, ...] = ()
    lo: float | str | None = None   # a number, or a name Limits resolves: "arena", "T-1", "N-1"
    hi: float | str | None = None
    choices: tuple[str, ...] = ()
    increasing: bool = False        # a list of ids: strictly increasing (so no id twice)
    doc: str = ""
    unit: str = ""

    def bounds(self, limits: Limits) -> tuple[float | None, float | None]:
        resolve = {"arena": limits.arena_side, "T-1": limits.n_targets - 1, "N-1": limits.n_uavs - 1}
        lo = resolve.get(self.lo, self.lo) if isinstance(self.lo, str) else self.lo
        hi = resolve.get(self.hi, self.hi) if isinstance(self.hi, str) else self.hi
        return lo, hi

    def dims(self, limits: Limits, lengths: dict[str, int]) -> tuple[int, ...]:
        """The exact shape, with variable lengths taken from `lengths` (letter -> length)."""
        fixed = {"N": limits.n_uavs, "T": limits.n_targets}
        return tuple(fixed[d] if d in fixed else lengths[d] if isinstance(d, str) else int(d) for d in self.shape)


VARIABLE = {"n": "N", "a": "N", "t": "T", "p": "N*T"}
"""Variable length letters and the fixed size that bounds them."""


INT = Spec("int", lo=0)
POS = Spec("float", (2,), lo=0.0, hi="arena")
FINITE = Spec("float")
NONNEG = Spec("float", lo=0.0)
PHASE = Spec("str", choices=("move", "align"))
MODE = Spec("str", choices=("train", "test"))

VERSION_SPEC = Spec("int", lo=VERSION, hi=VERSION, doc="schema version of the message contract")


def wire(spec: Spec, doc: str, unit: str = "") -> Any:
    """A message field: its spec (kind, shape, range) with its doc and unit, the one place it is declared."""
    return field(metadata={"spec": replace(spec, doc=doc, unit=unit)})


@dataclass(frozen=True)
class Message:
    """Base of every message: the header fields and generic encode/decode."""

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
        out: dict[str, Any] = {"v": VERSION}
        for name in self.field_names():
            out[name] = _plain(getattr(self, name))
        return out

    def encode(self) -> bytes:
        return _ENCODE(self.to_dict())

    @classmethod
    def encode_plain(cls, header: tuple[str, str, int, int, float, float], fields: dict[str, Any]) -> bytes:
        """The bytes `encode` gives for a message with this header (run, sender, step, seq, sim_time, wall_time)
        and these fields, given as plain Python values (lists, not arrays): the batch path, with no message
        object. Every field of the message must be there (KeyError naming the one that is not)."""
        return cls.encode_row(header, [fields[name] for name in cls.own_specs()])

    @classmethod
    def encode_row(cls, header: tuple[str, str, int, int, float, float], values: Sequence[Any]) -> bytes:
        """`encode_plain` with the message's own fields as a row in their declared order (`own_specs()`): no dict
        per message, for the world's thousand sensor messages a phase."""
        return _ENCODE(_out_struct(cls)(VERSION, *header, *values))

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
        msg = object.__new__(cls)          # every field checked: filled in directly (a frozen init costs a
        msg.__dict__.update(values)        # setattr per field; decoding is the hot path of every node)
        return msg

    @classmethod
    @functools.cache
    def checkers(cls, limits: Limits) -> dict[str, Checker]:
        """Every field's checker for a run's limits (built once per class and limits)."""
        return {name: _checker(spec, limits, f"{cls.TYPE}.{name}") for name, spec in cls.specs().items()}

    @classmethod
    def decode(cls, payload: bytes, limits: Limits) -> Any:
        """Strictly decode a msgpack payload; raises MessageError naming what is wrong. The compiled codec
        decodes and checks it at C speed; whatever it refuses goes through `from_dict`, the reference checker,
        which names exactly what is wrong (so every refusal has the same reason either way)."""
        return cls.of_wire(cls.wire(payload, limits), limits)

    @classmethod
    def of_wire(cls, struct: Any, limits: Limits) -> Any:
        """The message of a struct `wire` checked, its array fields as numpy arrays."""
        return _message_of(cls, struct, limits)

    @classmethod
    def wire(cls, payload: bytes, limits: Limits) -> Any:
        """The payload decoded and fully checked, as the compiled codec's struct (plain lists, no arrays): what
        the recorder needs, which writes the content as sent and reads only a few fields of most messages."""
        if len(payload) > MAX_MESSAGE_BYTES:
            raise MessageError(f"{cls.TYPE}: {len(payload)} bytes is over the {MAX_MESSAGE_BYTES} byte limit")
        codec = _codec(cls, limits)
        try:
            struct = codec.decoder.decode(payload)
            codec.check_lengths(struct)
            return struct
        except (msgspec.DecodeError, msgspec.ValidationError, _Refused):
            cls.from_dict(cls.unpack(payload), limits)          # raises, naming what is wrong
            raise MessageError(f"{cls.TYPE}: refused by the compiled codec only (a bug: the two must agree)") from None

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
        for name, spec in cls.specs().items():
            if spec.doc:
                props[name]["description"] = spec.doc + (f" ({spec.unit})" if spec.unit else "")
        return {"$schema": "https://json-schema.org/draft/2020-12/schema", "title": f"prl.{cls.TYPE}",
                "type": "object", "properties": props, "required": list(props), "additionalProperties": False}


HEADER = ("run", "sender", "step", "seq", "sim_time", "wall_time")
_ENCODE = msgspec.msgpack.Encoder().encode
"""msgpack, the same bytes as msgpack.packb(use_bin_type=True) gives (tested), about 3x faster."""


def encoded_once(value: Any) -> msgspec.Raw:
    """A plain field value encoded once, for `encode_plain` to put as it is into many messages (the same bytes
    as the value itself: a 1000-UAV team mask costs 7 us to encode, per message)."""
    return msgspec.Raw(_ENCODE(value))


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
        return _scalar_checker(spec, lo, hi, label)
    if spec.kind not in _ELEMENT_TYPES:
        raise ValueError(f"{label}: unsupported array kind {spec.kind}")
    letter = spec.shape[0] if spec.shape[0] in VARIABLE else None
    bound = {"N": limits.n_uavs, "T": limits.n_targets, "N*T": limits.n_uavs * limits.n_targets}.get(
        VARIABLE.get(letter, ""), 0)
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


def _scalar_checker(spec: Spec, lo: float | None, hi: float | None, label: str) -> Checker:
    """A scalar field's checker: the common valid case (the exact type, in range) in one expression, anything else
    through `_scalar`, which converts an int given for a float or raises naming what is wrong."""
    low = -math.inf if lo is None else lo
    high = math.inf if hi is None else hi
    if spec.kind == "str":
        choices = frozenset(spec.choices)
        return lambda value, lengths: value if type(value) is str and len(value) <= MAX_KEY_LEN and (
            not choices or value in choices) else _scalar(value, spec, lo, hi, label)
    if spec.kind == "int":
        return lambda value, lengths: value if type(value) is int and low <= value <= high \
            else _scalar(value, spec, lo, hi, label)
    if spec.kind == "float":           # NaN fails both comparisons; inf fails the finiteness test
        return lambda value, lengths: value if type(value) is float and low <= value <= high \
            and value - value == 0.0 else _scalar(value, spec, lo, hi, label)
    return lambda value, lengths: _scalar(value, spec, lo, hi, label)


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


# ---- the compiled codec ------------------------------------------------------------------------
# The same declarations, compiled: per message type and run (its Limits), a msgspec Struct whose field types
# carry every kind, exact type, shape and bound, so msgspec decodes and checks a payload in C. What a type
# annotation cannot say (fields sharing a variable length, increasing ids) is checked after, in one pass.

MAX_COUNTS = 4096             # keys of a `counts` map
_INT64 = (-(1 << 63), (1 << 63) - 1)
_DOUBLE = sys.float_info.max  # a float within +-this is finite: NaN fails both bounds


class _Refused(Exception):
    """The compiled codec's own checks failed: the reference checker says why."""


@dataclass(frozen=True)
class _Codec:
    decoder: msgspec.msgpack.Decoder
    arrays: tuple[tuple[str, Any, int], ...]           # (field, numpy dtype, trailing fixed size or 0)
    letters: tuple[Callable[[Any], tuple], ...]         # per group of fields sharing a variable length: its values
    increasing: Callable[[Any], tuple]                 # the values of the fields of strictly increasing ids

    def check_lengths(self, struct: Any) -> None:
        for group in self.letters:
            if len(set(map(len, group(struct)))) != 1:
                raise _Refused
        for ids in self.increasing(struct):
            if not all(map(operator.lt, ids, ids[1:])):
                raise _Refused


def _wire_type(spec: Spec, limits: Limits) -> Any:
    """The msgspec type of one field: kind, exact element type, shape and bounds, resolved for `limits`."""
    if spec.kind == "counts":
        key = Annotated[str, msgspec.Meta(max_length=MAX_KEY_LEN)]
        return Annotated[dict[key, Annotated[int, msgspec.Meta(ge=0)]], msgspec.Meta(max_length=MAX_COUNTS)]
    lo, hi = spec.bounds(limits)
    if spec.kind == "str":
        item: Any = Literal[spec.choices] if spec.choices else Annotated[str, msgspec.Meta(max_length=MAX_KEY_LEN)]
    elif spec.kind == "bool":
        item = bool
    elif spec.kind == "int":
        floor, ceiling = _INT64 if spec.shape else (None, None)     # array elements must fit int64
        item = Annotated[int, msgspec.Meta(ge=floor if lo is None else lo, le=ceiling if hi is None else hi)]
    else:
        item = Annotated[float, msgspec.Meta(ge=-_DOUBLE if lo is None else lo, le=_DOUBLE if hi is None else hi)]
    bounds = {"N": limits.n_uavs, "T": limits.n_targets, "N*T": limits.n_uavs * limits.n_targets}
    for d in reversed(spec.shape):
        if d in VARIABLE:
            item = Annotated[list[item], msgspec.Meta(max_length=bounds[VARIABLE[d]])]
        else:
            n = bounds[d] if isinstance(d, str) else int(d)
            item = Annotated[list[item], msgspec.Meta(min_length=n, max_length=n)]
    return item


@functools.cache
def _codec(cls: type[Message], limits: Limits) -> _Codec:
    specs = cls.specs()
    struct = msgspec.defstruct(f"{cls.TYPE}Wire", [(name, _wire_type(spec, limits)) for name, spec in specs.items()],
                               forbid_unknown_fields=True)
    letters: dict[str, list[str]] = {}
    for name, spec in specs.items():
        if spec.shape and spec.shape[0] in VARIABLE:
            letters.setdefault(str(spec.shape[0]), []).append(name)
    arrays = tuple((name, _DTYPES[spec.kind], int(spec.shape[1]) if len(spec.shape) > 1 else 0)
                   for name, spec in specs.items() if spec.shape)
    return _Codec(msgspec.msgpack.Decoder(struct), arrays,
                  tuple(_getter(g) for g in letters.values() if len(g) > 1),
                  _getter([name for name, spec in specs.items() if spec.increasing]))


def _getter(names: list[str]) -> Callable[[Any], tuple]:
    """The values of fields `names` of a struct, as a tuple (operator.attrgetter gives a bare value for one name)."""
    if len(names) > 1:
        return operator.attrgetter(*names)
    if names:
        one = operator.attrgetter(names[0])
        return lambda struct: (one(struct),)
    return lambda struct: ()


@functools.cache
def _out_struct(cls: type[Message]) -> type:
    """A struct of the message's fields in wire order, untyped: msgspec encodes it as the map `encode` writes
    (the same bytes), with no dict built per message."""
    return msgspec.defstruct(f"{cls.TYPE}Out", [(name, Any) for name in ("v", *HEADER, *cls.own_specs())])


def _message_of(cls: type[Message], struct: Any, limits: Limits) -> Any:
    """The message object of a checked struct, its array fields as numpy arrays."""
    values = msgspec.structs.asdict(struct)
    del values["v"]
    for name, dtype, inner in _codec(cls, limits).arrays:
        value = values[name]
        if inner:                                # rows of checked length: flattened in C, 1.6x faster than np.array
            values[name] = np.fromiter(itertools.chain.from_iterable(value), dtype=dtype,
                                       count=len(value) * inner).reshape(len(value), inner)
        elif dtype is np.bool_:                  # checked bools: one byte each, 2-3x faster than np.array
            values[name] = np.frombuffer(bytearray(value), dtype=np.bool_)
        else:                                    # checked numbers of one type: np.array is 1.5x faster than fromiter
            values[name] = np.array(value, dtype=dtype)
    msg = object.__new__(cls)
    msg.__dict__.update(values)
    return msg


# ---- the message types ------------------------------------------------------------------------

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
    as N booleans per message (`team`, 2 MB a phase at 1000 UAVs); v5 lists who did not (`absent`); v6's NodeStats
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
