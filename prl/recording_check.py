"""After a recorder died, stalled or gave up: recover its damaged files and count, per channel, what the
recording lost against what the publishers report having sent (every start of each)."""

from __future__ import annotations

import json
from pathlib import Path

from rich.console import Console

from prl.mcap_io import McapFileError, read_mcap, read_recordings, recover


def recover_damaged(paths: list[Path], console: Console) -> list[Path]:
    """Rewrite each damaged file into FILE.recovered.mcap (complete and indexed); returns the readable files (the
    complete ones and the recovered copies). A file that cannot be recovered is reported and left out."""
    readable = []
    for path in paths:
        if path.name.endswith(".recovered.mcap"):
            continue
        try:
            if read_mcap(path).complete:
                readable.append(path)
                continue
            dst = path.with_name(path.stem + ".recovered.mcap")
            _, count = recover(path, dst)
            console.print(f"prl up: {path} was damaged; recovered {count} messages into {dst}")
            readable.append(dst)
        except (McapFileError, OSError) as exc:
            console.print(f"[red]prl up: {path}: cannot be recovered: {exc}[/red]")
    return readable


def sent_totals(reports: list[list[dict[str, int]]]) -> dict[str, int]:
    """Messages sent per key: the sum over every publisher's reports (one `sent` dict per start of it)."""
    sent: dict[str, int] = {}
    for starts in reports:
        for counts in starts:
            for key, count in counts.items():
                sent[key] = sent.get(key, 0) + count
    return sent


def report_loss(files: list[Path], sent: dict[str, int], console: Console) -> dict[str, int]:
    """Print and return, per channel, how many of the messages sent the recording in `files` lacks."""
    recorded: dict[str, int] = {}
    for contents in read_recordings(files) if files else []:
        for topic, msgs in contents.by_topic().items():
            recorded[topic] = recorded.get(topic, 0) + len(msgs)
    lost = {key: count - recorded.get(key, 0) for key, count in sorted(sent.items()) if count > recorded.get(key, 0)}
    lines = "\n".join(f"  {key}: {n} of {sent[key]} lost" for key, n in lost.items())
    console.print(f"[red]prl up: the recording is incomplete: at least {sum(lost.values())} messages lost[/red]"
                  + (f" on {len(lost)} channels:\n{lines}" if lost else ""))
    return lost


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
