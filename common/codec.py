"""The message declarations compiled: the one checker of every received message, the encoder, the JSON schemas.

Per message type and run (its `Limits`), a msgspec Struct whose field types carry every kind, exact type, shape
and bound, so msgspec decodes and checks a payload in C. What a type annotation cannot say (fields sharing a
variable length, increasing ids) is checked right after, in one pass. A refusal raises `MessageError` naming the
message type, the field (with its index) and the value: `Command.destination[1]: expected float <= 2.0, got 2.5`.
"""

from __future__ import annotations

import functools
import itertools
import operator
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Annotated, Any, ClassVar, Literal, Protocol

import msgspec
import numpy as np

from common.contract import MAX_COUNTS, MAX_KEY_LEN, MAX_MESSAGE_BYTES, VARIABLE, VERSION, Limits, MessageError, Spec
from common.validation import explain, short

HEADER = ("run", "sender", "step", "seq", "sim_time", "wall_time")
_INT64 = (-(1 << 63), (1 << 63) - 1)
_DOUBLE = sys.float_info.max  # a float within +-this is finite: NaN fails both bounds
_DTYPES = {"float": np.float64, "int": np.int64, "bool": np.bool_}
_ENCODE = msgspec.msgpack.Encoder().encode
"""msgpack, the same bytes as msgpack.packb(use_bin_type=True) gives (tested), faster."""


class Message(Protocol):
    """What the codec needs of a message type (common.messages.Message): its name and its fields' specs."""

    TYPE: ClassVar[str]

    @classmethod
    def specs(cls) -> dict[str, Spec]: ...

    @classmethod
    def own_specs(cls) -> dict[str, Spec]: ...


# ---- decoding: the one checker ---------------------------------------------------------------------------------

@dataclass(frozen=True)
class _Checks:
    """What a type annotation cannot say of one struct (a message, or one row of a bundle), and `fits`, the check
    compiled from it."""

    letters: tuple[tuple[str, ...], ...]                     # groups of fields sharing a variable length
    lengths: tuple[Callable[[Any], tuple], ...]              # per group: its fields' values
    increasing: tuple[str, ...]                              # fields of strictly increasing ids
    increasing_values: Callable[[Any], tuple]
    fits: Callable[[Any], bool]                              # whether a struct fits: the valid path, every node's

    def refusal(self, where: str, struct: Any) -> str:
        """Why `struct` (named `where`) does not fit."""
        for group in self.lengths:
            if len(set(map(len, group(struct)))) != 1:
                return _length_refusal(where, self, struct)
        return _increasing_refusal(where, self, struct)


@dataclass(frozen=True)
class _Codec:
    decoder: msgspec.msgpack.Decoder
    arrays: tuple[tuple[str, Any, int], ...]                 # (field, numpy dtype, trailing fixed size or 0)
    checks: _Checks
    rows: tuple[tuple[str, _Checks], ...]                    # a bundle's rows field and each row's checks
    max_bytes: int


def checked(cls: type[Message], payload: bytes, limits: Limits) -> Any:
    """The payload decoded and fully checked, as the compiled codec's struct (plain lists, no arrays); raises
    MessageError naming the field and the value that do not fit."""
    codec = _codec(cls, limits)
    if len(payload) > codec.max_bytes:
        raise MessageError(f"{cls.TYPE}: {len(payload)} bytes is over the {codec.max_bytes} byte limit")
    try:
        struct = codec.decoder.decode(payload)
    except msgspec.ValidationError as exc:
        raise MessageError(_refusal(cls.TYPE, cls.specs(), payload, str(exc))) from None
    except msgspec.DecodeError as exc:
        raise MessageError(f"{cls.TYPE}: not a msgpack map ({exc})") from None
    if not codec.checks.fits(struct):
        raise MessageError(codec.checks.refusal(cls.TYPE, struct))
    for name, checks in codec.rows:
        rows = getattr(struct, name)
        ids = [row.uav for row in rows]
        if not all(map(operator.lt, ids, ids[1:])):
            raise MessageError(f"{cls.TYPE}.{name}: rows' UAV ids must be strictly increasing, got {short(ids)}")
        step, sim_time, fits = struct.step, struct.sim_time, checks.fits
        for i, row in enumerate(rows):
            if not fits(row):
                raise MessageError(checks.refusal(f"{cls.TYPE}.{name}[{i}]", row))
            row.step, row.sim_time = step, sim_time      # each row read on its own, as the UAV's message
    return struct


def wire_struct(cls: type[Message], limits: Limits) -> Any:
    """The compiled struct type of a message type for a run (`msgspec.convert` checks a plain map against it)."""
    return _codec(cls, limits).decoder.type


def message_of(cls: type[Message], struct: Any, limits: Limits) -> Any:
    """The message object of a checked struct, its array fields as numpy arrays."""
    values = msgspec.structs.asdict(struct)
    del values["v"]
    for name, dtype, inner in _codec(cls, limits).arrays:       # a bundle's rows stay checked structs
        value = values[name]
        if inner:                                # rows of checked length: flattened in C
            values[name] = np.fromiter(itertools.chain.from_iterable(value), dtype=dtype,
                                       count=len(value) * inner).reshape(len(value), inner)
        elif dtype is np.bool_:                  # checked bools: one byte each
            values[name] = np.frombuffer(bytearray(value), dtype=np.bool_)
        else:                                    # checked numbers of one type
            values[name] = np.array(value, dtype=dtype)
    msg = object.__new__(cls)                    # every field checked: filled in directly (a frozen init costs a
    msg.__dict__.update(values)                  # setattr per field; decoding is the hot path of every node)
    return msg


def _length_refusal(type_name: str, codec: _Checks, struct: Any) -> str:
    """Which field's length differs from the first of its group's."""
    for names, values in zip(codec.letters, codec.lengths):
        sizes = list(map(len, values(struct)))
        other = next((i for i, size in enumerate(sizes) if size != sizes[0]), None)
        if other is not None:
            return (f"{type_name}.{names[other]}: expected a list of length {sizes[0]} (as {names[0]}), "
                    f"got length {sizes[other]}")
    raise AssertionError("no group of fields differs in length")


def _increasing_refusal(type_name: str, codec: _Checks, struct: Any) -> str:
    """Which field's ids are not strictly increasing."""
    for name, ids in zip(codec.increasing, codec.increasing_values(struct)):
        if not all(map(operator.lt, ids, ids[1:])):
            return f"{type_name}.{name}: ids must be strictly increasing, got {short(ids)}"
    raise AssertionError("every id list increases")


def _refusal(type_name: str, specs: dict[str, Spec], payload: bytes, text: str) -> str:
    """msgspec's reason as ours: `Command.destination[1]: expected float <= 2.0, got 2.5`."""
    try:
        data = msgspec.msgpack.decode(payload)
    except (msgspec.DecodeError, RecursionError):     # nested deeper than Python's stack: no value to show
        data = "?"
    refusal = explain(text, data)
    if not refusal.path:                  # about the whole map: a field missing, unknown, or not a map at all
        return f"{type_name}: {refusal.reason}"
    if refusal.path == ("v",):
        return f"{type_name}.v: this code speaks schema version {VERSION}, got {short(refusal.value)}"
    spec = specs.get(str(refusal.path[0]))
    if spec is not None and spec.kind == "rows" and len(refusal.path) > 2:
        spec = dict(spec.row).get(str(refusal.path[2]))
    return f"{refusal.where(type_name)}: {refusal.got(spec.choices if spec is not None else ())}"


def _wire_type(spec: Spec, limits: Limits) -> Any:
    """The msgspec type of one field: kind, exact element type, shape and bounds, resolved for `limits`."""
    if spec.kind == "counts":
        key = Annotated[str, msgspec.Meta(max_length=MAX_KEY_LEN)]
        return Annotated[dict[key, Annotated[int, msgspec.Meta(ge=0)]], msgspec.Meta(max_length=MAX_COUNTS)]
    if spec.kind == "rows":
        row: Any = _row_struct(spec, limits)
        return Annotated[list[row], msgspec.Meta(max_length=limits.n_uavs)]
    lo, hi = spec.bounds(limits)
    if spec.kind == "str":
        item: Any = Literal[spec.choices] if spec.choices else Annotated[str, msgspec.Meta(max_length=MAX_KEY_LEN)]
    elif spec.kind == "bool":
        item = bool
    elif spec.kind == "int":
        floor, ceiling = _INT64 if spec.shape else (None, None)     # array elements must fit int64
        item = Annotated[int, msgspec.Meta(ge=floor if lo is None else lo, le=ceiling if hi is None else hi)]
    elif spec.kind == "float":
        item = Annotated[float, msgspec.Meta(ge=-_DOUBLE if lo is None else lo, le=_DOUBLE if hi is None else hi)]
    else:
        raise ValueError(f"unsupported field kind {spec.kind!r}")
    for d in reversed(spec.shape):
        if isinstance(d, str) and d in VARIABLE:
            item = Annotated[list[item], msgspec.Meta(max_length=limits.size(VARIABLE[d]))]
        else:
            n = limits.size(d) if isinstance(d, str) else int(d)
            item = Annotated[list[item], msgspec.Meta(min_length=n, max_length=n)]
    return item


@functools.cache
def _row_struct(spec: Spec, limits: Limits) -> type:
    """The struct of one row of a bundle: its fields typed as a message's are; read with the bundle's `step` and
    `sim_time` set on it (`checked`), as the UAV's own message would carry them."""
    return msgspec.defstruct("RowWire", [(name, _wire_type(s, limits)) for name, s in spec.row],
                             forbid_unknown_fields=True, dict=True)


def _checks(specs: dict[str, Spec]) -> _Checks:
    letters: dict[str, list[str]] = {}
    for name, spec in specs.items():
        if spec.shape and spec.shape[0] in VARIABLE and spec.kind != "rows":
            letters.setdefault(str(spec.shape[0]), []).append(name)
    groups = tuple(tuple(g) for g in letters.values() if len(g) > 1)
    increasing = tuple(name for name, spec in specs.items() if spec.increasing)
    return _Checks(groups, tuple(_getter(list(g)) for g in groups), increasing, _getter(list(increasing)),
                   _compiled_fits(groups, increasing))


def _compiled_fits(groups: tuple[tuple[str, ...], ...], increasing: tuple[str, ...]) -> Callable[[Any], bool]:
    """`fits` as one straight Python function over the declared field names (no loop set up, no generator per
    struct): 2.4x faster than the generic loop on a 500-row SensorsBundle (0.92 against 2.2 ms, a timing loop)."""
    lines = ["def fits(s):"]
    for first, *rest in groups:
        lines.append(f"    n = len(s.{first})")
        lines += [f"    if len(s.{name}) != n: return False" for name in rest]
    for name in increasing:
        lines += [f"    x = s.{name}", "    if len(x) > 1 and not all(map(lt, x, x[1:])): return False"]
    namespace: dict[str, Any] = {"lt": operator.lt}
    exec("\n".join([*lines, "    return True"]), namespace)      # the names are declared fields, identifiers
    return namespace["fits"]


def max_bytes(specs: dict[str, Spec], limits: Limits) -> int:
    """The largest payload of a message type: MAX_MESSAGE_BYTES, and for a bundle as much again per possible row
    (a row lists at most N peers and T targets, each in well under ROW_ENTRY_BYTES)."""
    rows = any(spec.kind == "rows" for spec in specs.values())
    return MAX_MESSAGE_BYTES + (limits.n_uavs * ROW_ENTRY_BYTES * (limits.n_uavs + limits.n_targets) if rows else 0)


ROW_ENTRY_BYTES = 64


@functools.cache
def _codec(cls: type[Message], limits: Limits) -> _Codec:
    specs = cls.specs()
    struct = msgspec.defstruct(f"{cls.TYPE}Wire", [(name, _wire_type(spec, limits)) for name, spec in specs.items()],
                               forbid_unknown_fields=True)
    arrays = tuple((name, _DTYPES[spec.kind], int(spec.shape[1]) if len(spec.shape) > 1 else 0)
                   for name, spec in specs.items() if spec.shape and spec.kind != "rows")
    rows = tuple((name, _checks(dict(spec.row))) for name, spec in specs.items() if spec.kind == "rows")
    return _Codec(msgspec.msgpack.Decoder(struct), arrays, _checks(specs), rows, max_bytes(specs, limits))


def _getter(names: list[str]) -> Callable[[Any], tuple]:
    """The values of fields `names` of a struct, as a tuple (operator.attrgetter gives a bare value for one name)."""
    if len(names) > 1:
        return operator.attrgetter(*names)
    if names:
        one = operator.attrgetter(names[0])
        return lambda struct: (one(struct),)
    return lambda struct: ()


# ---- encoding ---------------------------------------------------------------------------------------------------

def encode_row(cls: type[Message], header: tuple[str, str, int, int, float, float], values: Sequence[Any]) -> bytes:
    """The bytes of a message of `cls` with this header (run, sender, step, seq, sim_time, wall_time) and its own
    fields as plain values (lists, not arrays) in their declared order: no message object, no dict."""
    return _ENCODE(_out_struct(cls)(VERSION, *header, *values))


def encode_map(content: dict[str, Any]) -> bytes:
    """A message's plain map (`Message.to_dict`) as msgpack."""
    return _ENCODE(content)


def row_out(cls: type[Message]) -> Any:
    """The struct a bundle's rows are encoded from, untyped, fields in wire order (`uav` first): `row_out(cls)(k,
    *values)` for each row of the `rows` list `encode_row` takes (msgspec encodes each as a map)."""
    out = _ROW_OUT.get(cls.TYPE)
    if out is None:
        spec = cls.specs()["rows"]
        out = _ROW_OUT[cls.TYPE] = msgspec.defstruct(f"{cls.TYPE}RowOut", [(name, Any) for name, _ in spec.row])
    return out


_ROW_OUT: dict[str, Any] = {}


def encoded_once(value: Any) -> msgspec.Raw:
    """A plain field value encoded once, for `encode_row` to put as it is into many messages (the same bytes
    as the value itself: a team-wide list need not be encoded once per message)."""
    return msgspec.Raw(_ENCODE(value))


@functools.cache
def _out_struct(cls: type[Message]) -> type:
    """A struct of the message's fields in wire order, untyped: msgspec encodes it as the map `encode` writes
    (the same bytes), with no dict built per message."""
    return msgspec.defstruct(f"{cls.TYPE}Out", [(name, Any) for name in ("v", *HEADER, *cls.own_specs())])


def plain(value: Any) -> Any:
    """A field's value as plain Python (lists, not arrays), the form sent as msgpack and recorded as JSON."""
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, np.floating):
        return float(value)
    if isinstance(value, np.bool_):
        return bool(value)
    if isinstance(value, (tuple, list)):
        return [plain(v) for v in value]
    if isinstance(value, dict):
        return {k: plain(v) for k, v in value.items()}
    if isinstance(value, msgspec.Struct):         # a bundle's row
        return {k: plain(v) for k, v in msgspec.structs.asdict(value).items()}
    return value


# ---- the JSON schema --------------------------------------------------------------------------------------------

def json_schema(cls: type[Message]) -> dict[str, Any]:
    """The JSON schema of a message type as the recorder writes it (JSON encoding of `to_dict`)."""
    props = {name: _described(spec) for name, spec in cls.specs().items()}
    return {"$schema": "https://json-schema.org/draft/2020-12/schema", "title": f"prl.{cls.TYPE}",
            "type": "object", "properties": props, "required": list(props), "additionalProperties": False}


def _described(spec: Spec) -> dict[str, Any]:
    """A field's schema with its doc and unit as its description."""
    out = _schema(spec)
    if spec.doc:
        out["description"] = spec.doc + (f" ({spec.unit})" if spec.unit else "")
    return out


def _schema(spec: Spec) -> dict[str, Any]:
    if spec.kind == "counts":
        return {"type": "object", "additionalProperties": {"type": "integer", "minimum": 0}}
    if spec.kind == "rows":
        props = {name: _described(s) for name, s in spec.row}
        return {"type": "array", "items": {"type": "object", "properties": props, "required": list(props),
                                           "additionalProperties": False}}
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
