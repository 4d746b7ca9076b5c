"""A recording written as a sequence of MCAP files, each complete and indexed on its own (rosbag2's
`--max-bag-size` / `--max-bag-duration` applied to MCAP), that survives a full disk.

The first file is `STEM.mcap`, the next `STEM.part2.mcap`, ... Every file starts with the recording's
metadata records and attachments (`prl.run`, `prl.world`, the calibration) and `prl.split` (the recording's
stem and the file's part number), so each one opens alone in Foxglove. The last file also holds whatever
`finish` is given (the recorder's `prl.counts`). A write error (ENOSPC, EIO, ...) stops the recording: the
current file is finished if the disk allows it, else left for `prl recover`; `error` says what happened, and
every later message is counted in `unwritten` instead of raising, so the node keeps running.
"""

from __future__ import annotations

import errno
import logging
from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import orjson

from common.provenance import pkg_version
from prl.recording.mcap_writer import Writer

CHUNK_SIZE = 256 * 1024
SPLIT_METADATA = "prl.split"

log = logging.getLogger("prl.recorder")


@dataclass(frozen=True)
class Split:
    """When a recording moves on to its next file: past `max_bytes` written (within one chunk), or past
    `max_log_ns` of log time since the file's first message; None: never."""

    max_bytes: int | None = None
    max_log_ns: int | None = None


class McapLog:
    """One MCAP file with one channel per topic, registered on first use."""

    def __init__(self, path: Path, live: Any = None, sequence: dict[str, int] | None = None):
        self.path = path
        self.live = live
        path.parent.mkdir(parents=True, exist_ok=True)
        self.stream = open(path, "wb")
        self.writer = Writer(self.stream, CHUNK_SIZE)
        self.writer.start(profile="", library=f"prl {pkg_version('prl')}")
        self.schemas: dict[str, int] = {}
        self.channels: dict[str, int] = {}
        self.sequence: dict[str, int] = defaultdict(int) if sequence is None else sequence
        self.first_log_time: int | None = None

    def channel(self, topic: str, schema_name: str, schema: bytes) -> int:
        channel = self.channels.get(topic)
        if channel is None:
            if schema_name not in self.schemas:
                self.schemas[schema_name] = self.writer.register_schema(schema_name, "jsonschema", schema)
            channel = self.channels[topic] = self.writer.register_channel(topic, "json", self.schemas[schema_name])
        return channel

    def write(self, topic: str, schema_name: str, schema: bytes, content: dict[str, Any] | bytes, log_time: int,
              publish_time: int, sequence: int | None = None) -> None:
        """Write one message: `content` as a dict, or already encoded as JSON bytes."""
        channel = self.channel(topic, schema_name, schema)
        if sequence is None:                 # counted here for the channels whose messages carry none
            sequence = self.sequence[topic]
            self.sequence[topic] = sequence + 1
        data = content if isinstance(content, bytes) else orjson.dumps(content, option=orjson.OPT_SERIALIZE_NUMPY)
        self.writer.add_message(channel, log_time, data, publish_time, sequence & 0xFFFFFFFF)
        if self.first_log_time is None:
            self.first_log_time = log_time
        if self.live is not None:
            self.live.log(topic, schema, data, log_time)

    def bytes_written(self) -> int:
        return self.stream.tell()

    def flush(self) -> None:
        self.writer.flush()

    def finish(self) -> None:
        self.writer.finish()
        self.stream.close()


class McapSequence:
    """The files of one recording; the recorder writes to it as to one file."""

    def __init__(self, path: Path, live: Any = None, split: Split = Split()):
        self.first_path, self.live, self.split = path, live, split
        self.splitting = split.max_bytes is not None or split.max_log_ns is not None
        self.paths: list[Path] = []
        self.metadata: dict[str, dict[str, str]] = {}
        self.attachments: list[dict[str, Any]] = []
        self.sequence: dict[str, int] = defaultdict(int)
        self.error: str | None = None
        self.unwritten = 0
        self.current: McapLog | None = None
        self.target = path                  # the file being opened or written (named if writing it fails)
        self._guard(self._open_next)

    # -- what every file carries --------------------------------------------------------------------
    def add_metadata(self, name: str, values: dict[str, str]) -> None:
        """A metadata record for this file and every later one of the recording."""
        self.metadata[name] = values
        self._guard(lambda: self._file.writer.add_metadata(name, values))

    def add_attachment(self, **attachment: Any) -> None:
        self.attachments.append(attachment)
        self._guard(lambda: self._file.writer.add_attachment(**attachment))

    # -- writing -------------------------------------------------------------------------------------
    def write(self, topic: str, schema_name: str, schema: bytes, content: dict[str, Any] | bytes, log_time: int,
              publish_time: int, sequence: int | None = None) -> None:
        if self.error is not None:
            self.unwritten += 1
            return
        if self.splitting and self._due(log_time) and not self._guard(self._rotate):
            self.unwritten += 1             # the next part could not be opened: this message is not written
            return
        current = self.current      # inline, not through _guard or _file: this is the per-message path
        assert current is not None  # there is one while no error stopped the recording
        try:
            current.write(topic, schema_name, schema, content, log_time, publish_time, sequence)
        except OSError as exc:
            self._fail(exc)
            self.unwritten += 1

    def flush(self) -> None:
        if self.error is None:
            self._guard(self._file.flush)

    def finish(self, final_metadata: dict[str, dict[str, str]]) -> None:
        """Finish the last file with `final_metadata` (e.g. the counts), its summary and index."""
        if self.error is None:
            for name, values in final_metadata.items():
                self._guard(lambda n=name, v=values: self._file.writer.add_metadata(n, v))
            self._guard(self._file.finish)
        else:
            self._close_quietly()

    # -- files -----------------------------------------------------------------------------------------
    @property
    def _file(self) -> McapLog:
        """The file being written: there is one while no error stopped the recording."""
        assert self.current is not None
        return self.current

    def _due(self, log_time: int) -> bool:
        cur, split = self.current, self.split
        if cur is None or cur.first_log_time is None:
            return False
        return ((split.max_bytes is not None and cur.bytes_written() >= split.max_bytes)
                or (split.max_log_ns is not None and log_time - cur.first_log_time >= split.max_log_ns))

    def _open_next(self) -> None:
        part = len(self.paths) + 1
        path = self.first_path if part == 1 else self.first_path.with_name(
            f"{self.first_path.stem}.part{part}{self.first_path.suffix}")
        self.target = path
        self.current = McapLog(path, self.live, self.sequence)
        self.paths.append(path)
        self.current.writer.add_metadata(SPLIT_METADATA, {"recording": self.first_path.stem, "part": str(part)})
        for name, values in self.metadata.items():
            self.current.writer.add_metadata(name, values)
        for attachment in self.attachments:
            self.current.writer.add_attachment(**attachment)

    def _rotate(self) -> None:
        self._file.finish()
        log.info("%s: complete; the recording goes on in part %d", self._file.path, len(self.paths) + 1)
        self._open_next()

    def _guard(self, action: Any) -> bool:
        """Run a write; on an OS error stop the recording with one clear error. True if it succeeded."""
        if self.error is not None:
            return False
        try:
            action()
            return True
        except OSError as exc:
            self._fail(exc)
            return False

    def _fail(self, exc: OSError) -> None:
        """Stop the recording with one clear error."""
        where = self.target
        cause = errno.errorcode.get(exc.errno, "") if exc.errno else ""
        self.error = f"write error{' ' + cause if cause else ''}: {exc.strerror or exc}"
        damaged = where if self.current is not None and self.current.path == where else None
        recover = (f"what was written can be recovered with `prl recover {damaged} --out ELSEWHERE.mcap`"
                   if damaged is not None else f"the parts before it are complete ({', '.join(map(str, self.paths))})")
        log.error("cannot write %s (%s): the recording stops here; %s; the mission goes on", where, self.error, recover)
        self._close_quietly()

    def _close_quietly(self) -> None:
        """Finish the current file if the disk lets it, else just close it (it stays recoverable)."""
        if self.current is None or self.current.stream.closed:
            return
        try:
            self.current.finish()
        except (OSError, ValueError):
            try:
                self.current.stream.close()
            except OSError:
                pass
