"""Message contracts: round trips for every type (hypothesis), strict rejection, JSON schemas, keys."""

import math

import jsonschema
import msgpack
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from common import keys
from common.contract import VARIABLE
from common.messages import (
    BUNDLE_TYPES,
    HEADER,
    MESSAGE_TYPES,
    Beacon,
    BeaconBundle,
    Command,
    CommandBundle,
    Learning,
    Limits,
    MessageError,
    NodeStats,
    Sensors,
    SensorsBundle,
    Status,
    WorldState,
)

LIMITS = Limits(n_uavs=3, n_targets=6, arena_side=2.0)
N, T = 3, 6

coord = st.floats(0.0, 2.0, allow_nan=False)
finite = st.floats(-1e12, 1e12, allow_nan=False)
nonneg = st.floats(0.0, 1e12, allow_nan=False)


def arr(elements, shape, dtype=float):
    return st.lists(elements, min_size=int(np.prod(shape)), max_size=int(np.prod(shape))).map(
        lambda xs: np.array(xs, dtype=dtype).reshape(shape))


def ids(bound):
    """A strictly increasing id list (numpy int64) with fewer than `bound` entries allowed."""
    return st.sets(st.integers(0, bound - 1), max_size=bound).map(lambda xs: np.array(sorted(xs), dtype=np.int64))


@st.composite
def sensors(draw):
    uav_ids, target_ids = draw(ids(N)), draw(ids(T))
    return Sensors(**{k: draw(v) for k, v in header.items()}, phase=draw(st.sampled_from(["move", "align"])),
                   mode=draw(st.sampled_from(["train", "test"])), episode=draw(st.integers(0, 10**6)),
                   own_pos=draw(arr(coord, (2,))), uav_ids=uav_ids, uav_pos=draw(arr(coord, (len(uav_ids), 2))),
                   target_ids=target_ids, target_pos=draw(arr(coord, (len(target_ids), 2))),
                   target_values=draw(arr(nonneg, (len(target_ids),))), absent=draw(ids(N)))


header = dict(run=st.just("r1"), sender=st.sampled_from(["world", "agent-2"]), step=st.integers(0, 2**40),
              seq=st.integers(0, 2**40), sim_time=nonneg, wall_time=nonneg)

STRATEGIES = {
    Sensors: sensors(),
    Command: st.builds(Command, **header, phase=st.sampled_from(["move", "align"]), destination=arr(coord, (2,)),
                       aim=st.integers(-1, T - 1)),
    Beacon: st.builds(Beacon, **header, pos=arr(coord, (2,)), aim=st.integers(-1, T - 1), tracked=ids(T)),
    Learning: st.builds(Learning, **header, mode=st.sampled_from(["train", "test"]), reward=nonneg,
                        epsilon=st.floats(0, 1), q_sensor=arr(finite, (4,)), q_motion=arr(finite, (4,)),
                        td_sensor=finite, td_motion=finite),
    WorldState: st.builds(WorldState, **header, mode=st.just("train"), episode=st.integers(0, 100),
                          uav_pos=arr(coord, (N, 2)), target_pos=arr(coord, (T, 2)), target_values=arr(nonneg, (T,)),
                          aims=arr(st.integers(-1, T - 1), (N,), np.int64),
                          tracked_uavs=arr(st.integers(0, N - 1), (3,), np.int64),
                          tracked_targets=arr(st.integers(0, T - 1), (3,), np.int64),
                          rewards=arr(nonneg, (N,)), live=arr(st.booleans(), (N,), bool)),
    Status: st.builds(Status, **header, state=st.sampled_from(["waiting", "running", "done"]),
                      clock=st.sampled_from(["lockstep", "async"]), train_steps=st.integers(0, 10**6),
                      test_steps=st.integers(0, 10**6), start_time=nonneg, step_s=nonneg,
                      fingerprint=st.text("0123456789abcdef", min_size=16, max_size=16)),
}
ROW_TYPES = tuple(STRATEGIES)
TYPES = (*ROW_TYPES, *MESSAGE_TYPES)
"""Every declared message: those on the wire, and the row types of the bundles (each checked as a message too)."""


def uav_rows(fields, max_size=N):
    """Rows for distinct UAVs 1..N in increasing order, each its id then the fields `fields` draws."""
    return st.sets(st.integers(1, N), max_size=max_size).flatmap(
        lambda uavs: st.tuples(*[fields for _ in uavs]).map(
            lambda drawn: [{"uav": k, **row} for k, row in zip(sorted(uavs), drawn)]))


def row_fields(cls):
    """A row type's own fields, plain, drawn from its message strategy."""
    return STRATEGIES[cls].map(lambda m: {name: m.to_dict()[name] for name in cls.own_specs()})


STRATEGIES.update({bundle: st.builds(bundle, **header, rows=uav_rows(row_fields(bundle.ROW))) for bundle in BUNDLE_TYPES})
STRATEGIES[NodeStats] = st.builds(
    NodeStats, **header, role=st.just("agent"), state=st.just("train"), msgs_in=st.integers(0, 10**9),
    msgs_out=st.integers(0, 10**9), dropped=st.integers(0, 10**9), link_lost=st.integers(0, 10**9),
    policy_errors=st.integers(0, 10**9), steps_per_s=nonneg, reward=finite,
    sent=st.dictionaries(st.text(min_size=1, max_size=30), st.integers(0, 10**9), max_size=5),
    uavs=uav_rows(st.fixed_dictionaries({"mode": st.sampled_from(["train", "test"]), "cycles": st.integers(0, 10**6),
                                         "last_step": st.integers(-1, 10**6), "steps_per_s": nonneg,
                                         "reward": finite, "link_lost": st.integers(0, 10**6),
                                         "policy_errors": st.integers(0, 10**6)})))
any_message = st.one_of(*STRATEGIES.values())


def test_every_type_has_a_strategy():
    assert set(STRATEGIES) == set(TYPES)


@settings(max_examples=300, deadline=None)
@given(any_message)
def test_round_trip_is_exact_and_validates_against_its_schema(msg):
    back = type(msg).decode(msg.encode(), LIMITS)
    assert back.to_dict() == msg.to_dict()
    jsonschema.validate(msg.to_dict(), type(msg).json_schema())


@settings(max_examples=200, deadline=None)
@given(any_message)
def test_the_batch_path_encodes_the_same_bytes(msg):
    """`encode_row` (the world's and agent hosts' batch path, no message object) gives `encode`'s bytes."""
    plain = msg.to_dict()
    header = tuple(plain[name] for name in HEADER)
    assert type(msg).encode_row(header, [plain[name] for name in type(msg).own_specs()]) == msg.encode()
    assert msg.encode() == msgpack.packb(plain, use_bin_type=True)       # the wire stays plain msgpack maps


@settings(max_examples=200, deadline=None)
@given(any_message, st.data())
def test_truncated_payloads_are_rejected(msg, data):
    payload = msg.encode()
    cut = data.draw(st.integers(0, len(payload) - 1))
    with pytest.raises(MessageError):
        type(msg).decode(payload[:cut], LIMITS)


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=300))
def test_random_bytes_never_raise_anything_but_message_error(blob):
    for cls in TYPES:
        try:
            cls.decode(blob, LIMITS)
        except MessageError:
            pass


def valid_command(**changes):
    base = Command(run="r1", sender="agent-1", step=3, seq=0, sim_time=3.6, wall_time=1.0, phase="move",
                   destination=np.array([1.0, 1.0]), aim=-1).to_dict()
    base.update(changes)
    return msgpack.packb(base)


@pytest.mark.parametrize("changes,message", [
    ({"v": 1}, r"Command\.v: this code speaks schema version 7, got 1"),
    ({"destination": [1.0, 2.5]}, r"Command\.destination\[1\]: expected float <= 2\.0, got 2\.5"),
    ({"destination": [1.0]}, r"Command\.destination: expected array of length >= 2, got \[1\.0\]"),
    ({"destination": [1.0, math.nan]}, r"Command\.destination\[1\]: .*got nan"),
    ({"aim": 6}, r"Command\.aim: expected int <= 5, got 6"),
    ({"aim": 1.5}, r"Command\.aim: expected int, got float 1\.5"),
    ({"phase": "jump"}, r"Command\.phase: not an allowed value, got 'jump' \(expected one of move, align\)"),
    ({"step": -1}, r"Command\.step: expected int >= 0, got -1"),
    ({"step": True}, r"Command\.step: expected int, got bool True"),
    ({"extra": 1}, r"Command: object contains unknown field extra"),
    ({"run": 7}, r"Command\.run: expected str, got int"),
])
def test_wrong_messages_are_rejected_with_a_reason(changes, message):
    with pytest.raises(MessageError, match=message):
        Command.decode(valid_command(**changes), LIMITS)


def valid_sensors(**changes):
    base = Sensors(run="r1", sender="world", step=3, seq=0, sim_time=3.6, wall_time=1.0, phase="move", mode="train",
                   episode=0, own_pos=np.array([1.0, 1.0]), uav_ids=np.array([0, 2]), uav_pos=np.ones((2, 2)),
                   target_ids=np.array([1, 4, 5]), target_pos=np.ones((3, 2)), target_values=np.ones(3),
                   absent=np.array([], dtype=np.int64)).to_dict()
    base.update(changes)
    return msgpack.packb(base)


@pytest.mark.parametrize("changes,message", [
    ({"uav_ids": [2, 0]}, r"Sensors\.uav_ids: ids must be strictly increasing, got \[2, 0\]"),
    ({"target_ids": [1, 1, 5]}, r"Sensors\.target_ids: ids must be strictly increasing"),
    ({"uav_ids": [0, 1, 2, 2]}, r"Sensors\.uav_ids: expected array of length <= 3"),
    ({"uav_pos": [[1.0, 1.0]]}, r"Sensors\.uav_pos: expected a list of length 2 \(as uav_ids\), got length 1"),
    ({"target_values": [1.0, 1.0]}, r"Sensors\.target_values: expected a list of length 3 \(as target_ids\)"),
    ({"target_ids": [1, 4, 6]}, r"Sensors\.target_ids\[2\]: expected int <= 5, got 6"),
    ({"uav_ids": [-1, 0]}, r"Sensors\.uav_ids\[0\]: expected int >= 0, got -1"),
])
def test_wrong_sensor_listings_are_rejected(changes, message):
    with pytest.raises(MessageError, match=message):
        Sensors.decode(valid_sensors(**changes), LIMITS)


def test_an_empty_listing_is_valid():
    msg = Sensors.decode(valid_sensors(uav_ids=[], uav_pos=[], target_ids=[], target_pos=[], target_values=[]), LIMITS)
    assert msg.uav_ids.shape == (0,) and msg.target_pos.shape == (0, 2)


def test_missing_field_and_oversized_payloads():
    data = msgpack.unpackb(valid_command())
    del data["aim"]
    with pytest.raises(MessageError, match="Command: object missing required field aim"):
        Command.decode(msgpack.packb(data), LIMITS)
    with pytest.raises(MessageError, match="byte limit"):
        Command.decode(b"\x00" * (2 << 20), LIMITS)


def test_keys_are_built_parsed_and_owned():
    assert keys.cmd("r1", 2) == "prl/r1/uav/2/cmd"
    assert keys.cmd("r1", [1, 2, 3, 7, 9, 10]) == "prl/r1/uav/1-3_7_9-10/cmd"
    assert keys.parse_uav("prl/r1/uav/2/beacon") == ("r1", (2,), "beacon")
    assert keys.parse_uav("prl/r1/uav/1-3_7/beacon") == ("r1", (1, 2, 3, 7), "beacon")
    for chunk in ("x", "0", "02", "1-1", "2_1", "1_2", "1-2_3", "3-1", "1-99999999", "", "1__2"):
        assert keys.parse_uav(f"prl/r1/uav/{chunk}/beacon") is None, chunk      # each set of UAVs has one name
    assert keys.sender_of(keys.sensors("r1", 3)) == "world"
    assert keys.sender_of(keys.cmd("r1", 3)) == "agent-3"
    assert keys.sender_of(keys.cmd("r1", [1, 2])) == "host-1-2"
    assert keys.sender_of(keys.host_stats("r1", [1, 4, 7, 8, 9])) == "host-1_4_7-9" == keys.identity_of([1, 4, 7, 8, 9])
    assert keys.sender_of(keys.host_stats("r1", 3)) == "agent-3"
    assert keys.alive_host(keys.host_alive("r1", [2, 3]), 3) == (2, 3)
    assert keys.alive_host(keys.host_alive("r1", [2, 3]), 2) is None
    assert keys.published_by_agent([1, 2]) == ["prl/*/uav/1-2/cmd", "prl/*/uav/1-2/beacon", "prl/*/uav/1-2/learning",
                                                "prl/*/stats/host/1-2", "prl/*/alive/host/1-2", "prl/*/alive/agent/1",
                                                "prl/*/alive/agent/2"]
    assert keys.everything("r1") == "prl/r1/**"
    assert keys.alive_uav(keys.alive("r1", "agent", 3), 3) == 3
    assert [keys.alive_uav(k, 3) for k in (keys.alive("r1", "agent", 4), keys.alive("r1", "agent", 0),
                                           keys.alive("r1", "recorder", 0), keys.alive("r1", "agent", "x"),
                                           keys.cmd("r1", 3))] == [None] * 5
    with pytest.raises(keys.KeyExpressionError):
        keys.check_run("bad/run*")


def test_a_field_is_declared_once_and_the_codec_checker_schema_and_contract_all_have_it():
    """Adding a field to a message is one line: this Beacon with a battery field, declared here, is encoded,
    strictly checked, described in the JSON schema and printed by `prl messages` with no other edit."""
    from dataclasses import dataclass

    import jsonschema

    from common.messages import Beacon, Spec, wire
    from prl.cli.contract import describe

    @dataclass(frozen=True)
    class BatteryBeacon(Beacon):
        battery: float = wire(Spec("float", lo=0.0, hi=1.0), "remaining battery", "fraction")
        TYPE = "BatteryBeacon"

    limits = Limits(3, 6, 2.0)
    msg = BatteryBeacon(run="r1", sender="agent-2", step=1, seq=0, sim_time=1.2, wall_time=1.0,
                        pos=np.array([1.0, 1.0]), aim=0, tracked=np.array([0, 3]), battery=0.5)
    back = BatteryBeacon.decode(msg.encode(), limits)
    assert back.battery == 0.5 and back.aim == 0
    with pytest.raises(MessageError, match="BatteryBeacon.battery"):
        BatteryBeacon.decode(msgpack.packb({**msg.to_dict(), "battery": 2.0}), limits)
    schema = BatteryBeacon.json_schema()
    assert schema["properties"]["battery"] == {"type": "number", "minimum": 0.0, "maximum": 1.0,
                                               "description": "remaining battery (fraction)"}
    jsonschema.validate(msg.to_dict(), schema)
    assert "battery" in BatteryBeacon.own_specs() and describe(BatteryBeacon.own_specs()["battery"])[2] == "[0.0, 1.0]"


def test_a_field_encoded_once_gives_the_same_bytes():
    from common.messages import encoded_once
    plain = EXAMPLES["Sensors"].to_dict()
    header = tuple(plain[name] for name in HEADER)
    row = [plain[name] for name in Sensors.own_specs()]
    assert Sensors.encode_row(header, [*row[:-1], encoded_once(row[-1])]) == Sensors.encode_row(header, row) == \
        msgpack.packb(plain, use_bin_type=True)


def fits(msg, limits=LIMITS):
    """An accepted message fits its declarations (an oracle on the output, independent of the codec): every field
    of its kind, shape and range, fields sharing a variable length of one length, id lists strictly increasing; a
    bundle's rows each so, their UAV ids strictly increasing."""
    return fits_fields(type(msg).specs(), msg.to_dict(), limits)


def fits_fields(specs, plain, limits):
    lengths = {}
    for name, spec in specs.items():
        value = plain[name]
        if spec.kind == "rows":
            assert type(value) is list and len(value) <= limits.n_uavs, name
            assert all(fits_fields(dict(spec.row), row, limits) for row in value)
            assert all(a["uav"] < b["uav"] for a, b in zip(value, value[1:])), name
            continue
        if spec.kind == "counts":
            assert all(type(k) is str and type(v) is int and v >= 0 for k, v in value.items()), name
            continue
        flat = [value]
        for d in spec.shape:
            size = lengths.setdefault(d, len(value)) if d in VARIABLE else limits.size(d) if isinstance(d, str) else d
            assert all(type(x) is list and len(x) == size for x in flat), (name, size)
            flat = [x for row in flat for x in row]
        kinds = {"int": (int,), "float": (float,), "bool": (bool,), "str": (str,)}[spec.kind]
        assert all(type(x) in kinds for x in flat), name
        lo, hi = spec.bounds(limits)
        assert all((lo is None or x >= lo) and (hi is None or x <= hi) for x in flat if spec.kind in ("int", "float"))
        assert spec.kind != "float" or all(math.isfinite(x) for x in flat), name
        assert not spec.choices or all(x in spec.choices for x in flat), name
        assert not spec.increasing or all(a < b for a, b in zip(flat, flat[1:])), name
    return True


def outcome(cls, payload):
    try:
        return "ok", cls.decode(payload, LIMITS)
    except MessageError as exc:
        return "refused", str(exc)


hostile_value = st.one_of(
    st.none(), st.booleans(), st.integers(-2**63, 2**64 - 1), st.floats(), st.text(max_size=300),
    st.sampled_from(["move", "align", "train", "test", "lockstep", "done", ""]),
    st.lists(st.one_of(st.floats(-1, 3), st.integers(-2, 7), st.booleans()), max_size=8),
    st.lists(st.lists(st.one_of(st.floats(-1, 3), st.integers(-1, 3)), min_size=1, max_size=3), max_size=4),
    st.lists(st.integers(-1, 7), max_size=7).map(sorted),
    st.dictionaries(st.text(max_size=5), st.one_of(st.integers(-2, 9), st.booleans()), max_size=3))


def sharing(cls, name):
    """The fields of `cls` whose length is the variable length of field `name` (its own included)."""
    specs = cls.specs()
    letter = specs[name].shape[0] if name in specs and specs[name].shape else None
    return {other for other, spec in specs.items() if letter in VARIABLE and spec.shape and spec.shape[0] == letter}


def names_what_is_wrong(cls, reason, changed):
    """A refusal names the message type and one of the fields changed, or a field sharing its length (or speaks of
    the whole map)."""
    named = set(changed).union(*(sharing(cls, name) for name in changed))
    return reason.startswith(f"{cls.TYPE}: ") or any(reason.startswith(f"{cls.TYPE}.{name}") for name in named)


@settings(max_examples=600, deadline=None)
@given(any_message, st.data())
def test_hostile_fields_are_refused_naming_the_field_or_accepted_only_when_they_fit(msg, data):
    """One to three fields of a valid message replaced by anything (right or wrong kind, shape, length, range),
    fields dropped or added: the codec refuses it naming the field, or accepts a message that fits."""
    plain = msg.to_dict()
    names = sorted(plain)
    changed = data.draw(st.lists(st.sampled_from(names), min_size=1, max_size=3, unique=True))
    for name in changed:
        change = data.draw(st.sampled_from(["replace", "replace", "replace", "drop"]))
        if change == "drop":
            del plain[name]
        else:
            plain[name] = data.draw(hostile_value)
    if data.draw(st.booleans()):
        plain[data.draw(st.text(max_size=8))] = 1
    cls = type(msg)
    verdict, result = outcome(cls, msgpack.packb(plain, use_bin_type=True))
    if verdict == "ok":
        assert fits(result)
    else:
        assert names_what_is_wrong(cls, result, set(changed) | {"v"}), result


HEAD = dict(run="r1", sender="world", step=3, seq=4, sim_time=3.6, wall_time=1.7e9)
EXAMPLES = {m.TYPE: m for m in (
    Sensors(**HEAD, phase="move", mode="train", episode=0, own_pos=np.array([0.5, 0.5]), uav_ids=np.array([0, 2]),
            uav_pos=np.array([[0.1, 0.2], [1.0, 1.5]]), target_ids=np.array([1, 4]),
            target_pos=np.array([[0.3, 0.3], [1.9, 0.0]]), target_values=np.array([3.0, 1.0]),
            absent=np.array([2])),
    Command(**HEAD, phase="align", destination=np.array([0.5, 1.0]), aim=2),
    Beacon(**HEAD, pos=np.array([0.5, 1.0]), aim=2, tracked=np.array([0, 2, 5])),
    Learning(**HEAD, mode="test", reward=2.5, epsilon=0.1, q_sensor=np.array([1.0, 2.0, 3.0, 4.0]),
             q_motion=np.array([0.0, -1.0, 0.5, 2.0]), td_sensor=0.1, td_motion=-0.2),
    WorldState(**HEAD, mode="train", episode=1, uav_pos=np.zeros((3, 2)), target_pos=np.ones((6, 2)),
               target_values=np.full(6, 2.0), aims=np.array([-1, 0, 5]), tracked_uavs=np.array([0, 1]),
               tracked_targets=np.array([0, 5]), rewards=np.array([0.0, 1.0, 2.0]), live=np.array([True, False, True])),
    Status(**HEAD, state="running", clock="lockstep", train_steps=10, test_steps=2, start_time=1.7e9, step_s=1.2,
           fingerprint="0123456789abcdef"),
    NodeStats(**HEAD, role="host", state="train", msgs_in=1, msgs_out=2, dropped=0, link_lost=0, steps_per_s=3.0,
              reward=1.0, sent={"prl/r1/uav/1/cmd": 3}, policy_errors=2,
              uavs=[{"uav": 1, "mode": "train", "cycles": 3, "last_step": 3, "steps_per_s": 3.0, "reward": 1.0,
                     "link_lost": 0, "policy_errors": 2}]))}
for _bundle in BUNDLE_TYPES:       # two rows each, UAVs 1 and 3, of the row type's example
    _row = {name: EXAMPLES[_bundle.ROW.TYPE].to_dict()[name] for name in _bundle.ROW.own_specs()}
    EXAMPLES[_bundle.TYPE] = _bundle(**HEAD, rows=[{"uav": 1, **_row}, {"uav": 3, **_row}])

CORPUS = [None, True, False, 0, 1, -1, 2, 5, 6, 2**63, 2**64 - 1, 0.0, 1.5, -0.5, 2.0, 2.5, math.nan, math.inf,
          -math.inf, "", "move", "align", "test", "x" * 257, [], [0], [1, 1], [2, 1], [0, 1], [0, 2, 5], [0, 6],
          [-1, 0], list(range(7)), [0.5, 0.5], [0.5, 2.5], [1, 1.5], [True, False, True], [True], [1, 0, 1],
          [[0.5, 0.5]], [[0.5, 0.5], [1, 1]], [[0.5, 0.5], [1, 1], [2, 0]], [[0.5]], [[0.5, True]], [[0.5, 3.0]],
          [2**63], [0.0, 1.0, 2.0, 3.0], [0.0, math.nan, 1.0, 2.0], {"a": 1}, {"a": -1}, {"a": True}]


@pytest.mark.parametrize("cls", TYPES, ids=lambda c: c.TYPE)
def test_every_field_set_to_each_hostile_value_is_refused_naming_it_or_fits(cls):
    """Every field of a valid message set, in turn, to each value of a corpus of right and wrong kinds, shapes,
    lengths (shared with other fields or not), orders and ranges: refused naming that field (or a field sharing
    its length), or accepted as a message that fits and keeps the value."""
    base = EXAMPLES[cls.TYPE].to_dict()
    wrong = []
    for name in base:
        for value in CORPUS:
            verdict, result = outcome(cls, msgpack.packb({**base, name: value}, use_bin_type=True))
            if verdict == "ok":
                kept = result.to_dict()[name]
                if not (fits(result) and (value != value or kept == value or kept == float(value))):
                    wrong.append((name, value, "accepted", kept))
            elif not names_what_is_wrong(cls, result, {name}) or "got" not in result:
                wrong.append((name, value, result))
    assert not wrong, wrong[:5]


@pytest.mark.parametrize("cls", [*BUNDLE_TYPES, NodeStats], ids=lambda c: c.TYPE)
def test_every_field_of_a_row_set_to_each_hostile_value_is_refused_naming_the_row_and_field_or_fits(cls):
    """A bundle is checked row by row as strictly as its row type's message: each field of its second row set, in
    turn, to each value of the corpus is refused naming `TYPE.rows[1].field` (or a field sharing its length), or
    accepted as a bundle that fits and keeps the value."""
    base = EXAMPLES[cls.TYPE].to_dict()
    field = "uavs" if cls is NodeStats else "rows"
    row_specs = dict(cls.specs()[field].row)
    wrong = []
    for name in row_specs:
        for value in CORPUS:
            rows = [dict(r) for r in base[field]] + [dict(base[field][0], uav=3)]
            rows[-1][name] = value
            verdict, result = outcome(cls, msgpack.packb({**base, field: rows[:1] + rows[-1:]}, use_bin_type=True))
            where = f"{cls.TYPE}.{field}[1]."
            shared = {other for other, spec in row_specs.items() if row_specs[name].shape and spec.shape
                      and spec.shape[0] == row_specs[name].shape[0] and spec.shape[0] in VARIABLE} | {name}
            if verdict == "ok":
                kept = result.to_dict()[field][1][name]
                if not (fits(result) and (value != value or kept == value or kept == float(value))):
                    wrong.append((name, value, "accepted", kept))
            elif not (any(result.startswith(where + other) for other in shared) or
                      (name == "uav" and result.startswith(f"{cls.TYPE}.{field}: rows' UAV ids"))):
                wrong.append((name, value, result))
    assert not wrong, wrong[:5]


def test_a_bundle_row_for_a_uav_its_key_does_not_name_is_refused():
    """The rows of a process's bundle are its UAVs': a row for another UAV is refused by key, naming it."""
    from common.node import check_rows

    bundle = CommandBundle.decode(EXAMPLES["CommandBundle"].encode(), LIMITS)
    check_rows(CommandBundle, keys.cmd("r1", [1, 2, 3]), bundle.rows)
    with pytest.raises(MessageError, match=r"CommandBundle\.rows\[1\]\.uav: UAV 3 is not one of this key's UAVs \(1-2\)"):
        check_rows(CommandBundle, keys.cmd("r1", [1, 2]), bundle.rows)


def test_a_bundle_reads_back_as_its_uavs_own_messages():
    """Each row of a bundle, with the bundle's header, is the message the UAV's own agent would have sent."""
    from common.messages import unbundle
    bundle = SensorsBundle.decode(EXAMPLES["SensorsBundle"].encode(), LIMITS)
    one, three = unbundle(SensorsBundle, bundle, LIMITS)
    assert one.to_dict() == three.to_dict() == EXAMPLES["Sensors"].to_dict()        # the world's sensors: its own
    beacons = unbundle(BeaconBundle, BeaconBundle.decode(EXAMPLES["BeaconBundle"].encode(), LIMITS), LIMITS)
    assert [b.sender for b in beacons] == ["agent-1", "agent-3"]
    assert all(b.step == HEAD["step"] and np.array_equal(b.tracked, [0, 2, 5]) for b in beacons)


def test_refusals_of_a_fixed_corpus_read_as_before():
    """Each kind of refusal, once, in full: the texts operators see in a node's log."""
    cases = [(Command, {"destination": [1.0, 2.5]}, "Command.destination[1]: expected float <= 2.0, got 2.5"),
             (Command, {"aim": "x"}, "Command.aim: expected int, got str 'x'"),
             (Sensors, {"uav_ids": [2, 0]}, "Sensors.uav_ids: ids must be strictly increasing, got [2, 0]"),
             (Beacon, {"tracked": [0, 9]}, "Beacon.tracked[1]: expected int <= 5, got 9"),
             (NodeStats, {"sent": {"k": -1}}, "NodeStats.sent: expected int >= 0, got {'k': -1}"),
             (CommandBundle, {"rows": [{**EXAMPLES["CommandBundle"].to_dict()["rows"][0], "aim": 9}]},
              "CommandBundle.rows[0].aim: expected int <= 5, got 9"),
             (CommandBundle, {"rows": EXAMPLES["CommandBundle"].to_dict()["rows"][::-1]},
              "CommandBundle.rows: rows' UAV ids must be strictly increasing, got [3, 1]"),
             (SensorsBundle, {"rows": [{**EXAMPLES["SensorsBundle"].to_dict()["rows"][0], "uav_ids": [2, 0]}]},
              "SensorsBundle.rows[0].uav_ids: ids must be strictly increasing, got [2, 0]")]
    for cls, change, text in cases:
        assert outcome(cls, msgpack.packb({**EXAMPLES[cls.TYPE].to_dict(), **change}))[1] == text


def test_older_messages_are_read_as_v7_and_other_versions_are_refused():
    """v4-v6 sent one message per UAV: it reads as a bundle of that one row (the UAV its key names), checked."""
    from common.messages import upgrade
    one = {**EXAMPLES["SensorsBundle"].to_dict(), "rows": EXAMPLES["SensorsBundle"].to_dict()["rows"][1:]}
    v6 = {**EXAMPLES["Sensors"].to_dict(), "v": 6}
    v4 = {**{k: v for k, v in v6.items() if k != "absent"}, "v": 4, "team": [True, True, False]}
    for old in (v4, v6, {**v6, "v": 5}):
        assert upgrade("SensorsBundle", old, (3,)) == one and list(upgrade("SensorsBundle", old, (3,))) == list(one)
        assert SensorsBundle.decode(msgpack.packb(upgrade("SensorsBundle", old, (3,))), LIMITS).rows[0].uav == 3
    stats = {**EXAMPLES["NodeStats"].to_dict(), "policy_errors": 0, "uavs": []}
    v5_stats = {k: v for k, v in stats.items() if k not in ("policy_errors", "uavs")}
    assert upgrade("NodeStats", {**v5_stats, "v": 5}) == stats == upgrade("NodeStats", {**v5_stats, "v": 4})
    assert list(upgrade("NodeStats", {**v5_stats, "v": 5})) == list(stats)
    beacon = {**EXAMPLES["Beacon"].to_dict(), "v": 4}
    assert upgrade("BeaconBundle", beacon, (1,))["rows"] == [EXAMPLES["BeaconBundle"].to_dict()["rows"][0]]
    with pytest.raises(MessageError, match="without its team list"):
        upgrade("SensorsBundle", {k: v for k, v in v4.items() if k != "team"}, (3,))
    with pytest.raises(MessageError, match="names one UAV, its key 2"):
        upgrade("BeaconBundle", beacon, (1, 2))
    with pytest.raises(MessageError, match="schema version 3 cannot be read"):
        upgrade("BeaconBundle", {**beacon, "v": 3}, (1,))


@pytest.mark.parametrize("cls", TYPES, ids=lambda c: c.TYPE)
def test_a_message_nested_deeper_than_pythons_stack_is_refused_not_raised(cls):
    """1 KB of nested arrays, or a valid map with one field nested 5000 deep: a MessageError, never a
    RecursionError out of the node that received it."""
    field = {**EXAMPLES[cls.TYPE].to_dict(), "run": None}
    nested = msgpack.packb(field)
    deep = b"\x91" * 5000 + b"\x00"
    nested = nested.replace(msgpack.packb(None), deep, 1)
    for payload in (b"\x91" * 1000 + b"\x00", nested):
        with pytest.raises(MessageError, match=cls.TYPE):
            cls.decode(payload, LIMITS)
