"""Reading MCAP recordings message by message, as far as they go, and rewriting a damaged file into a complete,
indexed one.

A recorder killed with SIGKILL leaves a file without summary: mcap's indexed reader cannot open it and its stream
reader raises at the broken chunk. `Recording.iter_messages` streams records, unpacks every complete chunk
(CRC-checked) and stops quietly at the first damaged record, saying where and why; it holds one chunk at a time.
`open_recordings` joins the files of a split recording into one `Recording`; `read_mcap` holds a whole file in
memory, for what needs every message at once.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field, fields, replace
from pathlib import Path

from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import (
    Attachment,
    Channel,
    Chunk,
    DataEnd,
    Footer,
    Header,
    Message,
    Metadata,
    Schema,
)
from mcap.stream_reader import StreamReader, breakup_chunk
from mcap.writer import CompressionType, Writer

from common.errors import PrlError
from prl.recording.writer import SPLIT_METADATA


class McapFileError(PrlError):
    """A file that is not MCAP at all, or that cannot be rewritten."""


@dataclass(frozen=True)
class _Stopped:
    """The last record of a damaged file: why reading stopped."""

    reason: str


def _records(path: Path) -> Iterator[object]:
    """Every record of `path` in file order, chunks unpacked (CRC-checked), up to the first damaged one, which
    ends the file as a `_Stopped`."""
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
                    yield from breakup_chunk(record, validate_crc=True)      # the whole chunk, or none of it
                else:
                    yield record
        except Exception as exc:  # noqa: BLE001 - any decoding failure ends a damaged file; we report it
            yield _Stopped(f"{type(exc).__name__}: {str(exc)[:120]}")


class _Ids:
    """A file's schemas and channels as the recording's: as they are in one file; the parts of a split recording
    renumbered by schema name and topic, in order of first appearance."""

    def __init__(self, joined: bool):
        self.joined = joined
        self.by_name: dict[str, int] = {}
        self.by_topic: dict[str, int] = {}

    def schema(self, record: Schema) -> Schema:
        if not self.joined:
            return record
        return replace(record, id=self.by_name.setdefault(record.name, len(self.by_name) + 1))

    def channel(self, record: Channel, schemas: dict[int, int]) -> Channel:
        """`schemas`: the file's schema ids -> the recording's."""
        if not self.joined:
            return record
        return replace(record, id=self.by_topic.setdefault(record.topic, len(self.by_topic) + 1),
                       schema_id=schemas.get(record.schema_id, 0))


@dataclass
class Recording:
    """One recording, a file or the files of a split one (`parts`, in order), read message by message.

    Each `iter_messages` is one pass; what it gathers (header, schemas, channels, metadata, attachments) fills in
    as it goes, `complete` and `stopped_by` at its end. The parts of a split recording read as one: channels and
    schemas renumbered by topic and name in order of first appearance, the metadata of every part, each
    attachment once. `missing`: part numbers absent between the ones given, which mark the whole damaged."""

    path: Path
    parts: list[Path] = field(default_factory=list)
    missing: list[int] = field(default_factory=list)
    header: Header | None = None
    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    metadata: list[Metadata] = field(default_factory=list)
    attachments: list[Attachment] = field(default_factory=list)
    complete: bool = False          # every file's footer was reached: each has its summary and index
    stopped_by: str | None = None   # why reading stopped early, for a damaged file

    def topic(self, message: Message) -> str:
        return self.channels[message.channel_id].topic

    def metadata_named(self, name: str) -> dict[str, str]:
        merged: dict[str, str] = {}
        for record in self.metadata:
            if record.name == name:
                merged.update(record.metadata)
        return merged

    def iter_messages(self) -> Iterator[Message]:
        """Every readable message, in part and file order; never raises on a truncated or damaged tail. A message
        comes after its channel (as MCAP requires): one on a channel not met yet is left out."""
        self.header, self.schemas, self.channels, self.metadata, self.attachments = None, {}, {}, [], []
        ids, attached_before = _Ids(joined=bool(self.parts)), set()
        complete, stopped = True, []
        for i, path in enumerate(self.parts or [self.path]):
            schemas: dict[int, int] = {}        # this file's ids -> the recording's
            channels: dict[int, int] = {}
            attached, ended = set(), False
            for record in _records(path):
                if isinstance(record, Message):
                    if record.channel_id in channels:
                        cid = channels[record.channel_id]
                        yield record if cid == record.channel_id else replace(record, channel_id=cid)
                elif isinstance(record, Schema) and record.id not in schemas:
                    schema = ids.schema(record)
                    schemas[record.id] = schema.id
                    self.schemas.setdefault(schema.id, schema)
                elif isinstance(record, Channel) and record.id not in channels:
                    channel = ids.channel(record, schemas)
                    channels[record.id] = channel.id
                    self.channels.setdefault(channel.id, channel)
                elif isinstance(record, Metadata):
                    self.metadata.append(record)
                elif isinstance(record, Attachment):
                    attached.add(record.name)
                    if record.name not in attached_before:      # a part repeats the recording's attachments
                        self.attachments.append(record)
                elif isinstance(record, Header) and i == 0:
                    self.header = record
                elif isinstance(record, Footer):
                    ended = True
                elif isinstance(record, _Stopped):
                    stopped.append(record.reason)
            attached_before |= attached
            complete = complete and ended
        self.complete, self.stopped_by = complete and not self.missing, stopped[0] if stopped else None
        if self.missing:
            self.stopped_by = f"part {', '.join(map(str, self.missing))} of the recording missing"

    def scan(self) -> Recording:
        """One pass keeping no message: what `iter_messages` gathers, `complete` and `stopped_by` included."""
        for _ in self.iter_messages():
            pass
        return self


@dataclass
class McapContents(Recording):
    """A recording with every readable message in memory, in file order."""

    messages: list[Message] = field(default_factory=list)

    @classmethod
    def load(cls, recording: Recording) -> McapContents:
        messages = list(recording.iter_messages())
        return cls(**{f.name: getattr(recording, f.name) for f in fields(recording)}, messages=messages)

    def by_topic(self) -> dict[str, list[Message]]:
        out: dict[str, list[Message]] = {}
        for m in self.messages:
            out.setdefault(self.topic(m), []).append(m)
        return out


def read_mcap(path: Path) -> McapContents:
    """Every message of every complete chunk of `path`, in memory; never raises on a truncated or damaged tail."""
    return McapContents.load(Recording(Path(path)))


def recover(src: Path, dst: Path) -> tuple[Recording, int]:
    """Rewrite the readable part of `src`, streamed, into a complete, indexed `dst`, then verify it by reading it
    back through its summary and chunk index; returns what was read and the verified message count."""
    recording = Recording(Path(src))
    first = next(_records(src), None)
    header = first if isinstance(first, Header) else None
    written = 0
    with open(dst, "wb") as f:
        writer = Writer(f, compression=CompressionType.ZSTD)
        writer.start(profile=header.profile if header else "", library=header.library if header else "prl recover")
        schema_ids, channel_ids = {0: 0}, {}

        def register_schema(old: int) -> None:
            s = recording.schemas[old]
            schema_ids[old] = writer.register_schema(s.name, s.encoding, s.data)

        def register_channel(old: int) -> None:
            ch = recording.channels[old]
            if ch.schema_id not in schema_ids and ch.schema_id in recording.schemas:
                register_schema(ch.schema_id)
            channel_ids[old] = writer.register_channel(ch.topic, ch.message_encoding, schema_ids.get(ch.schema_id, 0),
                                                       ch.metadata)

        for m in recording.iter_messages():         # schemas and channels registered as their messages come
            if m.channel_id not in channel_ids:
                register_channel(m.channel_id)
            writer.add_message(channel_ids[m.channel_id], m.log_time, m.data, m.publish_time, m.sequence)
            written += 1
        for old in sorted(set(recording.schemas) - set(schema_ids)):          # and those no message used
            register_schema(old)
        for old in sorted(set(recording.channels) - set(channel_ids)):
            register_channel(old)
        for record in recording.metadata:
            writer.add_metadata(record.name, record.metadata)
        for a in recording.attachments:
            writer.add_attachment(a.create_time, a.log_time, a.name, a.media_type, a.data)
        writer.finish()
    try:
        count, back = _indexed_count(dst)
    except McapError as exc:
        raise McapFileError(f"{dst}: the rewritten file does not read back: {exc}") from None
    if count != written or back != count:
        raise McapFileError(f"{dst}: wrote {written} messages but read back {back} (summary {count})")
    return recording, count


def _indexed_count(path: Path) -> tuple[int, int]:
    """The message count `path`'s summary states, and how many messages its chunk index leads to, reading one
    chunk at a time (mcap's `iter_messages` in file order holds every chunk at once)."""
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
        assert summary is not None and summary.statistics is not None       # the library's writer wrote both
        back = 0
        for index in summary.chunk_indexes:
            f.seek(index.chunk_start_offset + 1 + 8)          # past the chunk record's opcode and length
            back += sum(isinstance(r, Message) for r in breakup_chunk(Chunk.read(ReadDataStream(f))))
    return summary.statistics.message_count, back


def in_start_order(paths: list[Path]) -> list[Path]:
    """Recordings in the order they were started (by modification time, then name: a file's parts are named in
    order)."""
    return sorted(paths, key=lambda p: (p.stat().st_mtime, p.name))


def _split_of(path: Path) -> dict[str, str]:
    """The `prl.split` metadata of `path` (its recording and part). The recorder writes it before any message; a
    `prl recover` copy, after its messages: there the summary's metadata index finds it."""
    split: dict[str, str] = {}
    for record in _records(path):
        if isinstance(record, (Message, DataEnd, Footer, _Stopped)):
            break
        if isinstance(record, Metadata) and record.name == SPLIT_METADATA:
            split.update(record.metadata)
    return split or _indexed_metadata(path, SPLIT_METADATA)


def _indexed_metadata(path: Path, name: str) -> dict[str, str]:
    """The metadata `name` of a file with a summary, read through its metadata index; {} for a file without."""
    merged: dict[str, str] = {}
    with open(path, "rb") as f:
        reader = make_reader(f)
        try:
            summary = reader.get_summary()
        except Exception:  # noqa: BLE001 - a damaged file has no summary to read
            return merged
        if summary is not None and summary.metadata_indexes:     # else mcap would read the whole file
            for record in reader.iter_metadata():
                if record.name == name:
                    merged.update(record.metadata)
    return merged


def open_recordings(paths: list[Path]) -> list[Recording]:
    """The recordings in `paths`, the files of a split one (same `prl.split` recording, ordered by part) joined
    into one, so a sequence counts as one mission: every message once. Of two files of one part (a damaged one
    and its `prl recover` copy) the complete one is taken (each read once to tell); a part missing between the
    ones given marks the whole damaged."""
    groups: dict[str, dict[int, list[Path]]] = {}
    for path in map(Path, paths):
        split = _split_of(path)
        key = f"{path.parent}/{split['recording']}" if "recording" in split else str(path)
        groups.setdefault(key, {}).setdefault(int(split.get("part", 1)), []).append(path)
    recordings = []
    for parts in groups.values():
        files = [_first_complete(parts[p]) for p in sorted(parts)]
        missing = sorted(set(range(1, max(parts) + 1)) - set(parts)) if len(parts) > 1 else []
        recordings.append(Recording(files[0], files if len(files) > 1 else [], missing))
    return recordings


def _first_complete(candidates: list[Path]) -> Path:
    """The first complete file of one part, else its first file."""
    if len(candidates) == 1:
        return candidates[0]
    return next((p for p in candidates if Recording(p).scan().complete), candidates[0])
