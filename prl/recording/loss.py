"""After a recorder died, stalled or gave up: recover its damaged files and count, per channel, what the
recording lost against what the publishers report having sent (every start of each)."""

from __future__ import annotations

import json
from pathlib import Path

from rich.console import Console

from common import keys
from common.messages import sent_counting_itself
from prl.recording.reading import McapFileError, Recording, open_recordings, recover


def recover_damaged(paths: list[Path], console: Console) -> list[Path]:
    """Rewrite each damaged file into FILE.recovered.mcap (complete and indexed); returns the readable files (the
    complete ones and the recovered copies). A file that cannot be recovered is reported and left out."""
    readable = []
    for path in paths:
        if path.name.endswith(".recovered.mcap"):
            continue
        try:
            if Recording(path).scan().complete:
                readable.append(path)
                continue
            dst = path.with_name(path.stem + ".recovered.mcap")
            _, count = recover(path, dst)
            console.print(f"prl up: {path} was damaged; recovered {count} messages into {dst}")
            readable.append(dst)
        except (McapFileError, OSError) as exc:
            path.with_name(path.stem + ".recovered.mcap").unlink(missing_ok=True)      # no partial copy left
            console.print(f"[red]prl up: {path}: cannot be recovered: {exc}[/red]")
    return readable


Report = tuple[int, int, dict[str, int]]
"""One NodeStats of a publisher: (its wall time in ns, its seq, the messages it had sent per key, itself
included on its own stats key)."""


def report_of(stats_key: str, seq: int, wall_time: float, sent: dict[str, int]) -> Report:
    """The Report of a NodeStats that came on `stats_key`."""
    return int(float(wall_time) * 1e9), int(seq), sent_counting_itself(sent, stats_key)


def exact_loss(paths: list[Path], run: str, heard: dict[str, list[Report]]) -> dict[str, int]:
    """Per channel, exactly how many of the messages the publishers report having sent the recording in `paths`
    (every file of the session, damaged ones read as far as they go) lacks.

    Every start of a publisher numbers its messages on each key from 0, so a key's recorded messages, in the
    order they were published, fall into one run per start (the seq goes back at a restart). Each start's last
    report (NodeStats: recorded, or `heard` live by the supervisor, keyed by sender) says how many it sent; a
    run belongs to the first start whose last report is not older than the run's first message. A start lacks
    max(reported, highest seq + 1) less the distinct seqs recorded: its gaps, its head and the tail its report
    covers. What a killed publisher sent after its last report is not counted: nobody reported it."""
    published: dict[str, list[tuple[int, int]]] = {}
    reports = {sender: list(rows) for sender, rows in heard.items()}
    for recording in open_recordings(paths) if paths else []:
        for message in recording.iter_messages():
            key = recording.topic(message)
            parts, sender = keys.parse(key), keys.sender_of(key)
            if parts is None or parts.run != run or sender is None:
                continue                  # derived channels, liveliness, invalid messages
            published.setdefault(key, []).append((message.publish_time, message.sequence))
            if parts.topic == "stats":
                content = json.loads(message.data)
                reports.setdefault(sender, []).append(
                    report_of(key, content["seq"], content["wall_time"], content["sent"]))
    starts = {sender: _last_of_each_start(rows) for sender, rows in reports.items()}
    sent_keys = {key for rows in starts.values() for _, _, sent in rows for key in sent} | set(published)
    lost: dict[str, int] = {}
    for key in sorted(sent_keys):
        sender, parts = keys.sender_of(key), keys.parse(key)
        if sender is None or parts is None or parts.run != run:
            continue
        n = _lost_on(key, _runs(published.get(key, [])), starts.get(sender, []))
        if n:
            lost[key] = n
    return lost


def _last_of_each_start(rows: list[Report]) -> list[Report]:
    """A publisher's reports, one per start (its last), in start order: a start begins where the seq goes back."""
    ordered = sorted(set((t, seq, tuple(sorted(sent.items()))) for t, seq, sent in rows))
    last: list[Report] = []
    for t, seq, sent in ordered:
        if last and seq > last[-1][1]:
            last[-1] = (t, seq, dict(sent))
        else:
            last.append((t, seq, dict(sent)))
    return last


def _runs(published: list[tuple[int, int]]) -> list[tuple[int, set[int]]]:
    """(first publish time, distinct seqs) of each start's messages on one key, in publish order."""
    runs: list[tuple[int, set[int]]] = []
    previous = None
    for t, seq in sorted(published):
        if previous is None or seq < previous:
            runs.append((t, set()))
        runs[-1][1].add(seq)
        previous = seq
    return runs


def _lost_on(key: str, runs: list[tuple[int, set[int]]], starts: list[Report]) -> int:
    expected = [sent.get(key, 0) for _, _, sent in starts]
    seen: list[set[int]] = [set() for _ in starts]
    lost = 0
    for first, seqs in runs:
        i = next((i for i, (t, _, _) in enumerate(starts) if t >= first), None)
        if i is None:           # a start with no report: only its gaps and head count
            lost += max(seqs) + 1 - len(seqs)
        else:
            seen[i] |= seqs
    for want, seqs in zip(expected, seen):
        lost += max(want, max(seqs, default=-1) + 1) - len(seqs)
    return lost


def print_loss(lost: dict[str, int], console: Console) -> None:
    if not lost:
        console.print("prl up: the recording lacks nothing the publishers reported having sent")
        return
    lines = "\n".join(f"  {key}: {n} lost" for key, n in lost.items())
    console.print(f"[red]prl up: the recording is incomplete: {sum(lost.values())} of the messages the publishers "
                  f"reported having sent are missing, on {len(lost)} channels:[/red]\n{lines}")


def channel_gaps(paths: list[Path]) -> dict[str, int] | None:
    """Per channel, the messages the recording (every file of this session) lacks against what the publishers
    reported having sent, from each recorder's own `prl.counts` (metadata only: no message is read). None when
    no file holds counts (the recorder did not finish one)."""
    from mcap.reader import make_reader

    recorded: dict[str, int] = {}
    reported: dict[str, int] = {}
    found = False
    for path in paths:
        try:
            with path.open("rb") as fh:
                records = [m for m in make_reader(fh).iter_metadata() if m.name == "prl.counts"]
        except Exception:           # noqa: BLE001 - a damaged file has no counts; its loss is counted elsewhere
            continue
        for record in records:
            found = True
            for key, text in record.metadata.items():
                row = json.loads(text)
                recorded[key] = recorded.get(key, 0) + int(row["recorded"])
                if row["reported"] is not None:
                    reported[key] = max(reported.get(key, 0), int(row["reported"]))
    if not found:
        return None
    return {key: n - recorded.get(key, 0) for key, n in sorted(reported.items()) if n > recorded.get(key, 0)}
