"""The recorder's MCAP writer (prl.recording.mcap_writer) writes, for any sequence of calls, byte for byte what the
mcap library's Writer writes for the same calls (hypothesis), and the library reads it back with its CRCs."""

from __future__ import annotations

import io

from hypothesis import given, settings
from hypothesis import strategies as st
from mcap.reader import make_reader
from mcap.writer import CompressionType
from mcap.writer import Writer as LibraryWriter

from prl.recording.mcap_writer import Writer

TIMES = st.integers(0, 2**63 - 1)
CALL = st.one_of(
    st.tuples(st.just("schema"), st.text(max_size=8), st.binary(max_size=40)),
    st.tuples(st.just("channel"), st.text(max_size=12)),
    st.tuples(st.just("message"), st.integers(0, 50), TIMES, st.binary(max_size=700), TIMES, st.integers(0, 2**32 - 1)),
    st.tuples(st.just("metadata"), st.text(max_size=8), st.dictionaries(st.text(max_size=5), st.text(max_size=5),
                                                                        max_size=3)),
    st.tuples(st.just("attachment"), TIMES, TIMES, st.text(max_size=8), st.binary(max_size=60)),
    st.tuples(st.just("flush"),),
)


def write(writer, calls: list[tuple]) -> None:
    writer.start(profile="", library="prl test")
    schemas, channels = [0], []
    for call in calls:
        kind = call[0]
        if kind == "schema":
            schemas.append(writer.register_schema(call[1], "jsonschema", call[2]))
        elif kind == "channel":
            channels.append(writer.register_channel(call[1], "json", schemas[-1]))
        elif kind == "message" and channels:
            writer.add_message(channels[call[1] % len(channels)], log_time=call[2], data=call[3], publish_time=call[4],
                               sequence=call[5])
        elif kind == "metadata":
            writer.add_metadata(call[1], call[2])
        elif kind == "attachment":
            writer.add_attachment(call[1], call[2], call[3], "application/octet-stream", call[4])
        elif kind == "flush":
            writer.flush()
    writer.finish()


@settings(max_examples=80, deadline=None)
@given(st.lists(CALL, max_size=120), st.sampled_from([64, 1024, 256 * 1024]))
def test_the_writer_writes_the_mcap_librarys_bytes_for_any_calls(calls, chunk_size):
    ours, theirs = io.BytesIO(), io.BytesIO()
    write(Writer(ours, chunk_size), calls)
    write(LibraryWriter(theirs, chunk_size=chunk_size, compression=CompressionType.ZSTD), calls)
    assert ours.getvalue() == theirs.getvalue()


def test_a_written_file_reads_back_with_its_crcs_checked():
    stream = io.BytesIO()
    writer = Writer(stream, 1024)
    writer.start(profile="", library="prl test")
    channel = writer.register_channel("/a", "json", writer.register_schema("s", "jsonschema", b"{}"))
    for i in range(500):
        writer.add_message(channel, log_time=1000 - i, data=b'{"i": %d}' % i, publish_time=i, sequence=i)
    writer.add_metadata("m", {"k": "v"})
    writer.finish()
    stream.seek(0)
    reader = make_reader(stream, validate_crcs=True)
    summary = reader.get_summary()
    assert summary.statistics.message_count == 500 and summary.statistics.message_start_time == 501
    assert len(summary.chunk_indexes) > 10
    got = [(m.sequence, m.log_time, m.data) for _, _, m in reader.iter_messages(log_time_order=False)]
    assert got == [(i, 1000 - i, b'{"i": %d}' % i) for i in range(500)]
    assert [m.metadata for m in reader.iter_metadata()] == [{"k": "v"}]
