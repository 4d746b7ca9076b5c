"""Long recordings read back: a sequence split by log time reads as one recording; the streaming reader reads split
and damaged recordings as written."""

from __future__ import annotations

import json

from mcap.reader import make_reader

from prl.recording.reading import Recording, open_recordings, read_mcap
from prl.recording.writer import McapSequence, Split


def test_a_sequence_split_by_log_time_reads_back_as_one_recording(tmp_path):
    seq = McapSequence(tmp_path / "rec.mcap", split=Split(max_log_ns=10))
    seq.add_metadata("prl.run", {"run": "r1"})
    for t in range(30):
        seq.write(f"/topic/{t % 2}", "prl.X", b"{}", {"t": t}, log_time=t, publish_time=t)
    seq.finish({"prl.counts": {"/topic/0": "15"}})
    assert [p.name for p in seq.paths] == ["rec.mcap", "rec.part2.mcap", "rec.part3.mcap"]
    for i, path in enumerate(seq.paths):
        part = read_mcap(path)
        assert part.complete and len(part.messages) == 10
        assert part.metadata_named("prl.run") == {"run": "r1"}
        assert part.metadata_named("prl.split") == {"recording": "rec", "part": str(i + 1)}
        assert ("prl.counts" in {m.name for m in part.metadata}) == (i == 2)   # the counts close the recording
    from prl.recording.reading import recover
    recover(seq.paths[1], tmp_path / "rec.part2.recovered.mcap")        # a copy of part 2: counted once
    (joined,) = open_recordings([*reversed(seq.paths), tmp_path / "rec.part2.recovered.mcap"])
    messages = list(joined.iter_messages())
    assert joined.complete and len(joined.parts) == 3
    assert [json.loads(m.data)["t"] for m in messages] == list(range(30))
    assert [joined.topic(m) for m in messages] == [f"/topic/{t % 2}" for t in range(30)]


def _as_written(path) -> list[tuple[str, int, int, bytes]]:
    """(topic, log time, sequence, data) of every message of a complete file, by mcap's indexed reader."""
    with open(path, "rb") as f:
        return [(ch.topic, m.log_time, m.sequence, m.data) for _, ch, m in make_reader(f).iter_messages(
            log_time_order=False)]


def test_the_streaming_reader_reads_split_and_damaged_recordings_as_written(tmp_path):
    """One message at a time, the parts of a split recording read as one (channels renumbered by topic, each
    message once, in part order), a truncated file up to its last complete chunk and a file with a flipped byte
    up to the chunk it spoiled, each saying why it stopped as `read_mcap` always has; `read_mcap` holds the same."""
    import numpy as np

    rng = np.random.default_rng(0)
    payloads = [json.dumps({"t": t, "pad": rng.bytes(300).hex()}).encode() for t in range(3000)]
    seq = McapSequence(tmp_path / "rec.mcap", split=Split(max_log_ns=1000))
    whole = McapSequence(tmp_path / "whole" / "rec.mcap")
    for t, data in enumerate(payloads):
        for s in (seq, whole):
            s.write(f"/topic/{t % 3}", f"prl.X{t % 3 // 2}", b"{}", data, log_time=t, publish_time=t)
    seq.finish({})
    whole.finish({})
    assert len(seq.paths) == 3           # parts 2 and 3 begin on /topic/1 and /topic/2: their channel ids differ
    (joined,) = open_recordings(seq.paths)
    streamed = [(joined.topic(m), m.log_time, m.sequence, m.data) for m in joined.iter_messages()]
    assert streamed == [row for path in seq.paths for row in _as_written(path)]
    assert joined.complete and joined.stopped_by is None and len(joined.parts) == len(seq.paths)
    assert [s.name for s in joined.schemas.values()] == ["prl.X0", "prl.X1"]

    written, data = _as_written(whole.paths[0]), whole.paths[0].read_bytes()
    with open(whole.paths[0], "rb") as f:
        chunks = make_reader(f).get_summary().chunk_indexes
    assert len(chunks) >= 6
    cut, flipped = tmp_path / "cut.mcap", bytearray(data)
    cut.write_bytes(data[:chunks[-2].chunk_start_offset + chunks[-2].chunk_length // 2])   # in the last but one
    flipped[chunks[1].chunk_start_offset + chunks[1].chunk_length // 2] ^= 0xFF             # in the second
    (tmp_path / "flipped.mcap").write_bytes(bytes(flipped))
    for path, last_chunk, stopped_by in ((cut, chunks[-3], "EndOfFile: "),
                                         (tmp_path / "flipped.mcap", chunks[0], "CRCValidationError")):
        recording = Recording(path)
        streamed = [(recording.topic(m), m.log_time, m.sequence, m.data) for m in recording.iter_messages()]
        assert streamed == [row for row in written if row[1] <= last_chunk.message_end_time]
        assert not recording.complete and recording.stopped_by.startswith(stopped_by), recording.stopped_by
        held = read_mcap(path)
        assert [(held.topic(m), m.log_time, m.sequence, m.data) for m in held.messages] == streamed
        assert held.stopped_by == recording.stopped_by
    from prl.recording.reading import recover
    recover(cut, tmp_path / "cut.recovered.mcap")        # over 1 MB: its metadata follows a chunk, found by its index
    (copy,) = open_recordings([cut, tmp_path / "cut.recovered.mcap"])
    assert copy.path == tmp_path / "cut.recovered.mcap"   # a damaged part is read from its complete copy
    assert [m.log_time for m in copy.iter_messages()] == [m.log_time for m in Recording(cut).iter_messages()]


def test_a_part_that_cannot_be_opened_stops_the_recording_counting_every_message_not_written(tmp_path, caplog):
    """The split moves on to part 2, which cannot be created (a folder stands at its path): the message that asked
    for it and every later one are counted unwritten, part 1 is complete, and the error names part 2."""
    (tmp_path / "rec.part2.mcap").mkdir()
    seq = McapSequence(tmp_path / "rec.mcap", split=Split(max_log_ns=10))
    for t in range(0, 50, 10):                  # the first in part 1; the second is due in part 2
        seq.write("/t", "s", b"{}", {"t": t}, t, t)
    seq.finish({})
    assert seq.error is not None and seq.unwritten == 4
    assert "rec.part2.mcap" in caplog.text and read_mcap(tmp_path / "rec.mcap").complete
