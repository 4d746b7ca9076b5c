"""Reading MCAP files as far as they go, and rewriting a damaged one into a complete, indexed file.

A recorder killed with SIGKILL leaves a file without summary: mcap's indexed reader cannot open it
and its stream reader raises at the broken chunk. `read_mcap` streams records, unpacks every complete
chunk (CRC-checked) and stops quietly at the first damaged record, saying where and why.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path

from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import (
    Attachment,
    Channel,
    Chunk,
    Footer,
    Header,
    Message,
    Metadata,
    Schema,
)
from mcap.stream_reader import StreamReader, breakup_chunk
from mcap.writer import CompressionType, Writer

from common.errors import PrlError


class McapFileError(PrlError):
    """A file that is not MCAP at all, or that cannot be rewritten."""


@dataclass
class McapContents:
    """Everything readable in one MCAP file, in file order."""

    path: Path
    header: Header | None = None
    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    messages: list[Message] = field(default_factory=list)
    metadata: list[Metadata] = field(default_factory=list)
    attachments: list[Attachment] = field(default_factory=list)
    complete: bool = False          # the footer was reached: the file has its summary and index
    stopped_by: str | None = None   # why reading stopped early, for a damaged file
    parts: list[Path] = field(default_factory=list)   # the files of a split recording, joined (read_recordings)

    def topic(self, message: Message) -> str:
        return self.channels[message.channel_id].topic

    def by_topic(self) -> dict[str, list[Message]]:
        out: dict[str, list[Message]] = {}
        for m in self.messages:
            out.setdefault(self.topic(m), []).append(m)
        return out

    def metadata_named(self, name: str) -> dict[str, str]:
        merged: dict[str, str] = {}
        for record in self.metadata:
            if record.name == name:
                merged.update(record.metadata)
        return merged


def read_mcap(path: Path) -> McapContents:
    """Read every message of every complete chunk; never raises on a truncated or damaged tail."""
    out = McapContents(Path(path))
    try:
        stream = open(path, "rb")
    except OSError as exc:
        raise McapFileError(f"{path}: cannot open: {exc}") from None
    with stream:
        if stream.read(8) != b"\x89MCAP0\r\n":
            raise McapFileError(f"{path}: not an MCAP file (bad magic)")
        stream.seek(0)
        try:
            for record in StreamReader(stream, emit_chunks=True, record_size_limit=1 << 30).records:
                if isinstance(record, Chunk):
                    for inner in breakup_chunk(record, validate_crc=True):
                        _take(out, inner)
                elif isinstance(record, Header):
                    out.header = record
                elif isinstance(record, Footer):
                    out.complete = True
                else:
                    _take(out, record)
        except Exception as exc:  # noqa: BLE001 - any decoding failure ends a damaged file; we report it
            out.stopped_by = f"{type(exc).__name__}: {str(exc)[:120]}"
    out.messages = [m for m in out.messages if m.channel_id in out.channels]
    return out


def _take(out: McapContents, record: object) -> None:
    if isinstance(record, Schema):
        out.schemas.setdefault(record.id, record)
    elif isinstance(record, Channel):
        out.channels.setdefault(record.id, record)
    elif isinstance(record, Message):
        out.messages.append(record)
    elif isinstance(record, Metadata):
        out.metadata.append(record)
    elif isinstance(record, Attachment):
        out.attachments.append(record)


def recover(src: Path, dst: Path) -> tuple[McapContents, int]:
    """Rewrite the readable part of `src` into a complete, indexed `dst`, then verify it by reading it
    back with the indexed reader; returns what was read and the verified message count."""
    contents = read_mcap(src)
    with open(dst, "wb") as f:
        writer = Writer(f, compression=CompressionType.ZSTD)
        h = contents.header
        writer.start(profile=h.profile if h else "", library=h.library if h else "prl recover")
        schema_ids = {0: 0}
        for old, schema in sorted(contents.schemas.items()):
            schema_ids[old] = writer.register_schema(schema.name, schema.encoding, schema.data)
        channel_ids = {old: writer.register_channel(ch.topic, ch.message_encoding, schema_ids.get(ch.schema_id, 0),
                                                    ch.metadata)
                       for old, ch in sorted(contents.channels.items())}
        for m in contents.messages:
            writer.add_message(channel_ids[m.channel_id], m.log_time, m.data, m.publish_time, m.sequence)
        for record in contents.metadata:
            writer.add_metadata(record.name, record.metadata)
        for a in contents.attachments:
            writer.add_attachment(a.create_time, a.log_time, a.name, a.media_type, a.data)
        writer.finish()
    try:
        with open(dst, "rb") as f:
            reader = make_reader(f)
            count = reader.get_summary().statistics.message_count
            back = sum(1 for _ in reader.iter_messages(log_time_order=False))
    except McapError as exc:
        raise McapFileError(f"{dst}: the rewritten file does not read back: {exc}") from None
    if count != len(contents.messages) or back != count:
        raise McapFileError(f"{dst}: wrote {len(contents.messages)} messages but read back {back} (summary {count})")
    return contents, count


def in_start_order(paths: list[Path]) -> list[Path]:
    """Recordings in the order they were started (by modification time, then name: a file's parts are named in
    order)."""
    return sorted(paths, key=lambda p: (p.stat().st_mtime, p.name))


def read_recordings(paths: list[Path]) -> list[McapContents]:
    """Read `paths` and join the files of a split recording (same `prl.split` recording, ordered by part) into
    one McapContents each, so a sequence counts as one mission: every message once. Of two files of one part (a
    damaged one and its `prl recover` copy) the complete one is taken; a part missing between the ones given
    marks the whole damaged."""
    groups: dict[str, dict[int, McapContents]] = {}
    for path in paths:
        contents = read_mcap(path)
        split = contents.metadata_named("prl.split")
        key = f"{Path(path).parent}/{split['recording']}" if "recording" in split else str(path)
        part = int(split.get("part", 1))
        held = groups.setdefault(key, {}).get(part)
        if held is None or (contents.complete and not held.complete):
            groups[key][part] = contents
    recordings = []
    for parts in groups.values():
        joined = join_parts([parts[p] for p in sorted(parts)])
        missing = sorted(set(range(1, max(parts) + 1)) - set(parts))
        if missing and len(parts) > 1:          # one file named alone is that file, complete on its own
            joined.complete = False
            joined.stopped_by = f"part {', '.join(map(str, missing))} of the recording missing"
        recordings.append(joined)
    return recordings


def join_parts(parts: list[McapContents]) -> McapContents:
    """The parts of one recording as one: channels and schemas by topic and name, messages in part order."""
    if len(parts) == 1:
        return parts[0]
    out = McapContents(parts[0].path, header=parts[0].header, complete=all(p.complete for p in parts),
                       stopped_by=next((p.stopped_by for p in parts if p.stopped_by), None))
    out.parts = [p.path for p in parts]
    schema_ids: dict[str, int] = {}
    channel_ids: dict[str, int] = {}
    attachments: set[str] = set()
    for part in parts:
        schemas = {0: 0}
        for old, schema in part.schemas.items():
            schemas[old] = schema_ids.setdefault(schema.name, len(schema_ids) + 1)
            out.schemas.setdefault(schemas[old], replace(schema, id=schemas[old]))
        channels = {}
        for old, channel in part.channels.items():
            channels[old] = channel_ids.setdefault(channel.topic, len(channel_ids) + 1)
            out.channels.setdefault(channels[old], replace(channel, id=channels[old],
                                                           schema_id=schemas.get(channel.schema_id, 0)))
        out.messages += [replace(m, channel_id=channels[m.channel_id]) for m in part.messages]
        out.metadata += part.metadata
        out.attachments += [a for a in part.attachments if a.name not in attachments]
        attachments |= {a.name for a in part.attachments}
    return out
