"""`prl inspect`, `prl plot` and `prl replay` on recorded MCAP files (complete or damaged)."""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

import msgpack
import numpy as np
from rich.console import Console
from rich.table import Table

from common import keys
from common.config import Scenario, load_scenario, load_scenario_text
from common.errors import ScenarioError
from common.messages import NodeStats, tracked_sets, upgrade
from prl.experiments import plots
from prl.recording.channels import message_type
from prl.recording.reading import McapContents


def recorded_scenario(contents: McapContents) -> Scenario:
    """The scenario stored in the file's metadata (the built-in paper scenario if there is none)."""
    meta = contents.metadata_named("prl.run")
    if "scenario_toml" in meta:
        try:
            return load_scenario_text(meta["scenario_toml"], meta.get("scenario", "recorded"), f"{contents.path} metadata")
        except ScenarioError:
            pass
    return load_scenario()


def _decoded(contents: McapContents, suffix: str) -> dict[str, list[dict[str, Any]]]:
    """JSON content of every message whose topic ends with `suffix`, by topic."""
    out: dict[str, list[dict[str, Any]]] = {}
    for m in contents.messages:
        topic = contents.topic(m)
        if topic.endswith(suffix):
            out.setdefault(topic, []).append(json.loads(m.data))
    return out


def reward_summary(contents: McapContents) -> dict[str, dict[str, Any]]:
    """Per UAV: cycles and mean reward in training and test, from its learning messages."""
    out = {}
    for topic, msgs in sorted(_decoded(contents, "/learning").items()):
        k = keys.parse_uav(topic)[1]
        row: dict[str, Any] = {}
        for mode in ("train", "test"):
            rewards = [m["reward"] for m in msgs if m["mode"] == mode]
            row[f"{mode}_cycles"] = len(rewards)
            row[f"{mode}_mean_reward"] = float(np.mean(rewards)) if rewards else None
        out[str(k)] = row
    return out


def inspect_dict(contents: McapContents) -> dict[str, Any]:
    topics = {}
    for topic, msgs in sorted(contents.by_topic().items()):
        schema = contents.schemas.get(contents.channels[msgs[0].channel_id].schema_id)
        topics[topic] = {"schema": schema.name if schema else "", "count": len(msgs),
                         "first_log_time_ns": min(m.log_time for m in msgs),
                         "last_log_time_ns": max(m.log_time for m in msgs)}
    times = [m.log_time for m in contents.messages]
    counts = {k: json.loads(v) for k, v in contents.metadata_named("prl.counts").items()}
    return {
        "file": str(contents.path), "parts": [str(p) for p in contents.parts], "complete": contents.complete,
        "stopped_by": contents.stopped_by,
        "messages": len(contents.messages),
        "time_range_ns": [min(times), max(times)] if times else None,
        "metadata": {r.name: dict(r.metadata) for r in contents.metadata},
        "attachments": [a.name for a in contents.attachments],
        "topics": topics,
        "counts": counts,
        "gaps": {k: v["gaps"] for k, v in counts.items() if v.get("gaps")},
        "rewards": reward_summary(contents),
    }


def print_inspection(info: dict[str, Any], console: Console) -> None:
    state = "complete (summary and index)" if info["complete"] else \
        f"[red]DAMAGED[/red]: read up to the first broken record ({info['stopped_by']}); `prl recover` rewrites it"
    parts = f" and {len(info['parts']) - 1} more parts of the same recording" if info["parts"] else ""
    console.print(f"[bold]{info['file']}[/bold]{parts}: {state}; {info['messages']} messages")
    run = info["metadata"].get("prl.run", {})
    if run:
        console.print(f"run {run.get('run')}, scenario {run.get('scenario')}, seed {run.get('seed')}, clock "
                      f"{run.get('clock')}, git {run.get('git_revision', '?')[:12]}, prl {run.get('version_prl')}, "
                      f"zenoh {run.get('version_eclipse-zenoh')}, host {run.get('recorder_host')}")
    if info["time_range_ns"]:
        a, b = info["time_range_ns"]
        console.print(f"log time {time.strftime('%Y-%m-%d %H:%M:%S', time.gmtime(a / 1e9))} UTC, "
                      f"{(b - a) / 1e9:.1f} s of simulated time")
    table = Table(title="topics")
    for h in ("topic", "schema", "count", "reported by publisher"):
        table.add_column(h, justify="right" if h in ("count", "reported by publisher") else "left")
    for topic, row in info["topics"].items():
        reported = info["counts"].get(topic, {}).get("reported")
        table.add_row(topic, row["schema"], str(row["count"]), "" if reported is None else str(reported))
    console.print(table)
    console.print(f"sequence gaps: {info['gaps'] or 'none'}" if info["counts"] else
                  "no count comparison stored (the recorder did not finish the file)")
    if info["rewards"]:
        rt = Table(title="reward per UAV")
        for h in ("UAV", "training cycles", "mean reward (training)", "test cycles", "mean reward (test)"):
            rt.add_column(h, justify="right")
        for k, r in info["rewards"].items():
            fmt = lambda v: "-" if v is None else f"{v:.4f}"  # noqa: E731
            rt.add_row(k, str(r["train_cycles"]), fmt(r["train_mean_reward"]), str(r["test_cycles"]),
                       fmt(r["test_mean_reward"]))
        console.print(rt)


def plot_file(contents: McapContents, out: Path) -> list[Path]:
    """Reward curves, q-value curves (Figures 3-4) and the last arena snapshot (Figure 2) as PNG files."""
    scenario = recorded_scenario(contents)
    written = []
    learning = {keys.parse_uav(t)[1]: [m for m in msgs if m["mode"] == "train"]
                for t, msgs in _decoded(contents, "/learning").items()}
    if learning:
        length = min(len(v) for v in learning.values())
        if length:
            curves = {f"UAV {k}": np.array([m["reward"] for m in v[:length]])[:, None] for k, v in sorted(learning.items())}
            plots.plot_learning_curves(curves, out / "reward.png", f"{scenario.name}: reward per UAV during training",
                                       window=min(50, length))
            written.append(out / "reward.png")
        first = learning[min(learning)]
        if first:
            for policy, fig in (("sensor", "fig3_sensor_q.png"), ("motion", "fig4_motion_q.png")):
                plots.plot_q_values(np.array([m[f"q_{policy}"] for m in first]), out / fig,
                                    f"{policy} q-values, UAV {min(learning)} (lambda = {scenario.learning.td_lambda:g})")
                written.append(out / fig)
    states = [s for msgs in _decoded(contents, "/world/state").values() for s in msgs]
    if states:
        s = states[-1]
        tracked = tracked_sets(s["tracked_uavs"], s["tracked_targets"], len(s["uav_pos"]), len(s["target_pos"]))
        plots.plot_arena(scenario, np.array(s["uav_pos"]), np.array(s["target_pos"]), np.array(s["target_values"]),
                         np.array(s["aims"]), tracked, out / "fig2_arena.png",
                         f"{scenario.name}: arena at cycle {s['step']}")
        written.append(out / "fig2_arena.png")
    return written


def _recorder_stats(topic: str) -> bool:
    parsed = keys.parse(topic)
    return parsed is not None and topic == keys.stats(parsed.run, "recorder", 0)


def replay(contents: McapContents, session: Any, run: str, speed: float, stop: Any) -> int:
    """Republish the recorded messages under run id `run`, paced by log time / speed (0: as fast as possible).

    Each message keeps its sender and sequence number, so a gap the original recording had shows again. A
    NodeStats message's `sent` counts become what this replay has republished for its sender so far (under the
    new run's keys): the original publishers' counts would name messages the recording never held, or keys of
    the old run, and make a complete replay look incomplete. The original recorder's own stats are left out: the
    recorder of the replay publishes its own on that key."""
    from common.bus import declare_blocking_publisher

    ours = [m for m in contents.messages if message_type(contents.topic(m)) is not None
            and not _recorder_stats(contents.topic(m))]
    ours.sort(key=lambda m: m.log_time)
    publishers: dict[str, Any] = {}
    republished: dict[str, dict[str, int]] = {}      # sender -> key -> messages put for it
    start_wall, start_log = time.monotonic(), ours[0].log_time if ours else 0
    sent = 0
    for m in ours:
        if stop.is_set():
            break
        key = keys.with_run(contents.topic(m), run)
        content = upgrade(message_type(contents.topic(m)).TYPE, json.loads(m.data))     # v4 recordings too
        content["run"] = run
        counts = republished.setdefault(str(content.get("sender")), {})
        if "sent" in content and message_type(contents.topic(m)) is NodeStats:
            content["sent"] = dict(counts)
        if speed > 0:
            delay = (m.log_time - start_log) / 1e9 / speed - (time.monotonic() - start_wall)
            if delay > 0 and stop.wait(delay):
                break
        if key not in publishers:
            publishers[key] = declare_blocking_publisher(session, key)
        publishers[key].put(msgpack.packb(content, use_bin_type=True))
        counts[key] = counts.get(key, 0) + 1
        sent += 1
    for pub in publishers.values():
        pub.undeclare()
    return sent
