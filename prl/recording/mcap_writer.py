"""An MCAP writer for many small messages: the bytes `mcap.writer.Writer` writes (chunked, zstd, message and chunk
indexes, statistics, a summary with offsets, CRCs), with the per-message path cut to one struct pack and a few
appends. The library's own `add_message` builds a record object and writes it field by field through a BytesIO
(`prl bench record` compares the two); every record other than
messages and their indexes is still written by the library's record classes. The library's options are fixed at
its defaults (every index, repeated schemas and channels, statistics, summary offsets, CRCs but no data CRC).
tests/test_mcap_writer.py checks the output is byte for byte the library's for the same calls.
"""

from __future__ import annotations

import struct
import sys
import zlib
from array import array
from collections import defaultdict
from typing import IO

import zstandard
from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import (
    Attachment,
    AttachmentIndex,
    Channel,
    Chunk,
    ChunkIndex,
    DataEnd,
    Footer,
    Header,
    McapRecord,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
    SummaryOffset,
)
from mcap.writer import MCAP0_MAGIC

_MESSAGE = struct.Struct("<BQHIQQ").pack         # opcode, record length, channel, sequence, log time, publish time
_MESSAGE_FIELDS = 2 + 4 + 8 + 8
_INDEX_HEAD = struct.Struct("<BQHI").pack         # opcode, record length, channel, records' length in bytes


def _u64_le(values: list[int]) -> bytes:
    """Unsigned 64-bit little-endian integers, packed in C."""
    packed = array("Q", values)
    if sys.byteorder != "little":
        packed.byteswap()
    return packed.tobytes()


class Writer:
    """Writes one MCAP stream: `start`, register schemas and channels, add messages, metadata and attachments,
    `flush` (ends the chunk in progress), `finish` (summary and footer; the stream stays open)."""

    def __init__(self, stream: IO[bytes], chunk_size: int):
        self.stream, self.chunk_size = stream, chunk_size
        self.schemas: dict[int, Schema] = {}
        self.channels: dict[int, Channel] = {}
        self.stats = Statistics(message_count=0, schema_count=0, channel_count=0, attachment_count=0,
                                metadata_count=0, chunk_count=0, message_start_time=0, message_end_time=0,
                                channel_message_counts=defaultdict(int))
        self.chunk_indexes: list[ChunkIndex] = []
        self.attachment_indexes: list[AttachmentIndex] = []
        self.metadata_indexes: list[MetadataIndex] = []
        self.chunk = bytearray()
        self.chunk_messages = 0
        self.chunk_start = self.chunk_end = 0
        self.message_index: dict[int, list[int]] = {}      # channel -> [log time, offset in the chunk, ...]
        self._zstd = zstandard.ZstdCompressor()            # the library's zstandard.compress, its context kept

    def start(self, profile: str, library: str) -> None:
        self.stream.write(MCAP0_MAGIC)
        self._write(Header(profile, library))

    def register_schema(self, name: str, encoding: str, data: bytes) -> int:
        schema = Schema(id=len(self.schemas) + 1, name=name, encoding=encoding, data=data)
        self.schemas[schema.id] = schema
        self.stats.schema_count += 1
        self._add_to_chunk(schema)
        return schema.id

    def register_channel(self, topic: str, message_encoding: str, schema_id: int) -> int:
        channel = Channel(id=len(self.channels) + 1, topic=topic, message_encoding=message_encoding,
                          schema_id=schema_id, metadata={})
        self.channels[channel.id] = channel
        self.stats.channel_count += 1
        self._add_to_chunk(channel)
        return channel.id

    def add_message(self, channel_id: int, log_time: int, data: bytes, publish_time: int, sequence: int) -> None:
        """One message into the chunk in progress (the hot path: no record object, one pack)."""
        chunk = self.chunk
        index = self.message_index.get(channel_id)
        if index is None:
            index = self.message_index[channel_id] = []
        index += (log_time, len(chunk))
        chunk += _MESSAGE(Opcode.MESSAGE, _MESSAGE_FIELDS + len(data), channel_id, sequence, log_time, publish_time)
        chunk += data
        if self.chunk_messages == 0:
            self.chunk_start = self.chunk_end = log_time
        elif log_time < self.chunk_start:
            self.chunk_start = log_time
        elif log_time > self.chunk_end:
            self.chunk_end = log_time
        self.chunk_messages += 1
        if len(chunk) > self.chunk_size:
            self._finish_chunk()

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        offset = self.stream.tell()
        self.stats.metadata_count += 1
        length = self._write(Metadata(name=name, metadata=data))
        self.metadata_indexes.append(MetadataIndex(offset=offset, length=length, name=name))

    def add_attachment(self, create_time: int, log_time: int, name: str, media_type: str, data: bytes) -> None:
        offset = self.stream.tell()
        self.stats.attachment_count += 1
        length = self._write(Attachment(create_time=create_time, log_time=log_time, name=name, media_type=media_type,
                                        data=data))
        self.attachment_indexes.append(AttachmentIndex(offset=offset, length=length, create_time=create_time,
                                                       log_time=log_time, data_size=len(data), name=name,
                                                       media_type=media_type))

    def flush(self) -> None:
        """End the chunk in progress (if it holds a message) and flush the stream."""
        self._finish_chunk()
        self.stream.flush()

    def finish(self) -> None:
        """The last chunk, the data end, the summary and the footer."""
        self._finish_chunk()
        self._write(DataEnd(0))
        summary_start = self.stream.tell()
        summary = RecordBuilder()
        offsets: list[SummaryOffset] = []
        groups = ((Opcode.SCHEMA, self.schemas.values()), (Opcode.CHANNEL, self.channels.values()),
                  (Opcode.STATISTICS, [self.stats]), (Opcode.CHUNK_INDEX, self.chunk_indexes),
                  (Opcode.ATTACHMENT_INDEX, self.attachment_indexes), (Opcode.METADATA_INDEX, self.metadata_indexes))
        for opcode, records in groups:
            group_start = summary.count
            for record in records:
                record.write(summary)
            offsets.append(SummaryOffset(group_opcode=opcode, group_start=summary_start + group_start,
                                         group_length=summary.count - group_start))
        offset_start = summary_start + summary.count
        for offset in offsets:
            offset.write(summary)
        data = summary.end()
        crc = zlib.crc32(struct.pack("<BQQQ", Opcode.FOOTER, 8 + 8 + 4, summary_start if data else 0, offset_start),
                         zlib.crc32(data))
        self.stream.write(data)
        self._write(Footer(summary_start=summary_start if data else 0, summary_offset_start=offset_start,
                           summary_crc=crc))
        self.stream.write(MCAP0_MAGIC)

    def _add_to_chunk(self, record: Schema | Channel) -> None:
        builder = RecordBuilder()
        record.write(builder)
        self.chunk += builder.end()
        if len(self.chunk) > self.chunk_size:
            self._finish_chunk()

    def _finish_chunk(self) -> None:
        if self.chunk_messages == 0:
            return                   # as the library: schemas and channels alone wait for the next message
        stats = self.stats           # every message is in a finished chunk before the statistics are written
        if stats.chunk_count == 0:
            stats.message_start_time, stats.message_end_time = self.chunk_start, self.chunk_end
        else:
            stats.message_start_time = min(stats.message_start_time, self.chunk_start)
            stats.message_end_time = max(stats.message_end_time, self.chunk_end)
        stats.chunk_count += 1
        stats.message_count += self.chunk_messages
        for channel_id, records in self.message_index.items():
            stats.channel_message_counts[channel_id] += len(records) // 2
        data = bytes(self.chunk)
        compressed = self._zstd.compress(data)
        chunk_start = self.stream.tell()
        chunk_length = self._write(Chunk(message_start_time=self.chunk_start, message_end_time=self.chunk_end,
                                         uncompressed_size=len(data), uncompressed_crc=zlib.crc32(data),
                                         compression="zstd", data=compressed))
        index_start = self.stream.tell()
        offsets: dict[int, int] = {}
        indexes = bytearray()
        for channel_id, records in self.message_index.items():    # hundreds a chunk: no format built per channel
            offsets[channel_id] = index_start + len(indexes)
            size = 8 * len(records)
            indexes += _INDEX_HEAD(Opcode.MESSAGE_INDEX, 6 + size, channel_id, size)
            indexes += _u64_le(records)
        self.stream.write(indexes)
        self.chunk_indexes.append(ChunkIndex(
            message_start_time=self.chunk_start, message_end_time=self.chunk_end, chunk_start_offset=chunk_start,
            chunk_length=chunk_length, message_index_offsets=offsets, message_index_length=len(indexes),
            compression="zstd", compressed_size=len(compressed), uncompressed_size=len(data)))
        self.chunk = bytearray()
        self.chunk_messages = 0
        self.message_index = {}

    def _write(self, record: McapRecord) -> int:
        """Write one record of the library's to the stream; its length in bytes."""
        builder = RecordBuilder()
        record.write(builder)
        data = builder.end()
        self.stream.write(data)
        return len(data)
