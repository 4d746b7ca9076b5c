"""Commands on recordings: `prl inspect`, `prl plot`, `prl recover` and `prl replay`."""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path
from typing import Any

from common.errors import PrlError
from common.zenoh_config import DEFAULT_ENDPOINT


def add_commands(sub: Any) -> None:
    for add in (add_inspect, add_recover, add_plot, add_replay):
        add(sub)


def add_inspect(sub: Any) -> None:
    ins = sub.add_parser("inspect", help="topics, counts, time range, metadata, gaps and rewards of MCAP files")
    ins.add_argument("files", nargs="+", metavar="FILE.mcap", help="files, or folders: all their recordings in order")
    ins.add_argument("--json", action="store_true", help="machine-readable output")
    ins.add_argument("--uav", type=int, metavar="K", help="list UAV K's own stream instead: every recorded row about "
                     "it (sensors, commands, beacons, learning) as its own message, one JSON object per line")
    ins.set_defaults(fn=cmd_inspect)


def cmd_inspect(args: argparse.Namespace) -> int:
    from rich.console import Console

    from prl.recording.inspect import inspect_dict, print_inspection, recorded_scenario, uav_stream
    from prl.recording.reading import open_recordings

    recordings = open_recordings(_recording_files(args.files))
    if args.uav is not None:
        n = recorded_scenario(recordings[0]).world.n_uavs
        if not 1 <= args.uav <= n:
            raise PrlError(f"--uav {args.uav}: the recorded scenario's UAVs are 1..{n}")
        try:
            for recording in recordings:
                for line in uav_stream(recording, args.uav):
                    print(json.dumps(line))
        except BrokenPipeError:          # a reader that stopped early (`| head`): what it took is the answer
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    infos = [inspect_dict(r) for r in recordings]
    if args.json:
        print(json.dumps(infos if len(infos) > 1 else infos[0], indent=2))
    else:
        console = Console(width=max(Console().width, 120))
        for info in infos:
            print_inspection(info, console)
    return 0


def _recording_files(names: list[str]) -> list[Path]:
    """The MCAP files named, a folder standing for every recording in it in the order they were started."""
    from prl.recording.reading import McapFileError, in_start_order

    files: list[Path] = []
    for f in map(Path, names):
        files += in_start_order(list(f.glob("*.mcap"))) if f.is_dir() else [f]
    if not files:
        raise McapFileError(f"{', '.join(names)}: no .mcap files")
    return files


def add_recover(sub: Any) -> None:
    recov = sub.add_parser("recover", help="rewrite the readable part of a damaged MCAP into a complete file")
    recov.add_argument("file", metavar="FILE.mcap")
    recov.add_argument("--out", help="output file (default FILE.recovered.mcap)")
    recov.set_defaults(fn=cmd_recover)


def cmd_recover(args: argparse.Namespace) -> int:
    from prl.recording.reading import recover

    src = Path(args.file)
    dst = Path(args.out) if args.out else src.with_name(src.stem + ".recovered.mcap")
    recording, count = recover(src, dst)
    state = "was complete" if recording.complete else f"was damaged ({recording.stopped_by})"
    print(f"{src} {state}; wrote {count} messages to {dst} and verified it with the indexed reader")
    return 0


def add_plot(sub: Any) -> None:
    plot = sub.add_parser("plot", help="reward and q-value curves and an arena snapshot from an MCAP file")
    plot.add_argument("file", metavar="FILE.mcap", help="a recording, or a folder: each recording in it (the parts "
                      "of a split recording as one)")
    plot.add_argument("--out", help="folder for the PNG files (default: beside the file)")
    plot.set_defaults(fn=cmd_plot)


def cmd_plot(args: argparse.Namespace) -> int:
    from prl.recording.inspect import plot_file
    from prl.recording.reading import open_recordings

    src = Path(args.file)
    recordings = open_recordings(_recording_files([args.file]))
    for recording in recordings:
        out = Path(args.out) if args.out else (src if src.is_dir() else src.parent) / recording.path.stem
        if args.out and len(recordings) > 1:
            out = out / recording.path.stem
        written = plot_file(recording, out)
        what = f"{recording.path}" + (f" and its {len(recording.parts) - 1} more parts" if recording.parts else "")
        print(f"{what}: wrote " + ", ".join(str(p) for p in written) if written else f"{what}: nothing to plot")
    return 0


def add_replay(sub: Any) -> None:
    rep = sub.add_parser("replay", help="republish a recording on zenoh under a new run id")
    rep.add_argument("file", metavar="FILE.mcap")
    rep.add_argument("--run", default="replay", help="run id to publish under (default replay)")
    rep.add_argument("--connect", default=DEFAULT_ENDPOINT, help=f"router endpoint (default {DEFAULT_ENDPOINT})")
    rep.add_argument("--speed", type=float, default=1.0, help="playback speed factor; 0 = as fast as possible")
    rep.set_defaults(fn=cmd_replay)


def cmd_replay(args: argparse.Namespace) -> int:
    from common.keys import check_run
    from common.zenoh_config import check_endpoint, load_config
    from common.zenoh_session import open_session
    from prl.recording.inspect import replay
    from prl.recording.reading import read_mcap
    from prl.runtime.lifecycle import stop_on_signals

    contents = read_mcap(Path(args.file))
    run, connect = check_run(args.run), check_endpoint(args.connect)
    stop = stop_on_signals()
    session = open_session(load_config("client", connect=[connect]), "replay", stop)
    try:
        sent = replay(contents, session, run, args.speed, stop)
    finally:
        session.close()
    print(f"replayed {sent} messages as run {run}")
    return 0
