"""The recording's channels: which message type each key carries, the JSON schema of every channel (our message
types, the derived channels, Foxglove's), and the compiled JSON encoder of a checked message."""

from __future__ import annotations

import functools
import json
from importlib import resources

import msgspec

from common import keys
from common.messages import MESSAGE_TYPES, Message
from prl.recording.derived import derived_schema

ALIVE_SCHEMA = {"type": "object", "title": "prl.Liveliness", "required": ["key", "role", "id", "alive"],
                "properties": {"key": {"type": "string"}, "role": {"type": "string"}, "id": {"type": "string"},
                               "alive": {"type": "boolean"}}}
INVALID_SCHEMA = {"type": "object", "title": "prl.Invalid", "required": ["key", "reason", "size", "payload_b64"],
                  "properties": {"key": {"type": "string"}, "reason": {"type": "string"},
                                 "size": {"type": "integer"}, "payload_b64": {"type": "string"}}}
BY_TYPE_NAME = {cls.TYPE: cls for cls in MESSAGE_TYPES}


@functools.lru_cache(maxsize=1 << 16)
def message_type(key: str) -> type[Message] | None:
    """The message type published on `key` (from the topic table, common.keys), or None for keys that are not
    ours or carry no messages."""
    name = keys.message_type_name(key)
    return BY_TYPE_NAME.get(name) if name is not None else None


TO_JSON = msgspec.json.Encoder().encode
"""A checked message's JSON, in C from its decoded struct: its fields in declared order, as the schema says (an
integer sent for a float field is written as that float)."""


@functools.cache
def schema_bytes(name: str) -> bytes:
    """The JSON schema of a channel's message type, by schema name (computed once per process)."""
    if name.startswith("foxglove."):
        return resources.files("prl.recording.foxglove_schemas").joinpath(f"{name.split('.', 1)[1]}.json").read_bytes()
    own = {"prl.Liveliness": ALIVE_SCHEMA, "prl.Invalid": INVALID_SCHEMA}.get(name) or derived_schema(name)
    if own is not None:
        return json.dumps(own).encode()
    return json.dumps(BY_TYPE_NAME[name.removeprefix("prl.")].json_schema()).encode()
