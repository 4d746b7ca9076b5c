"""`prl inspect`, `prl plot` and `prl replay` on recorded MCAP files (complete or damaged)."""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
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
from prl.recording.reading import McapContents, Recording


def recorded_scenario(recording: Recording) -> Scenario:
    """The scenario stored in the file's metadata (the built-in paper scenario if there is none)."""
    meta = recording.metadata_named("prl.run")
    if "scenario_toml" in meta:
        try:
            return load_scenario_text(meta["scenario_toml"], meta.get("scenario", "recorded"),
                                      f"{recording.path} metadata")
        except ScenarioError:
            pass
    return load_scenario()


@dataclass
class _Topic:
    channel_id: int         # of its first message
    first_log_time_ns: int
    last_log_time_ns: int
    count: int = 0


@dataclass
class Tally:
    """What `prl inspect` and `prl plot` keep of one pass over a recording: per topic its count and log-time
    range; per UAV its rewards by mode (from the learning rows); the train q-values of the lowest-numbered UAV; the
    last message of each world-state topic. Topics in order of first appearance."""

    topics: dict[str, _Topic] = field(default_factory=dict)
    rewards: dict[int, dict[str, list[float]]] = field(default_factory=dict)
    q_uav: int | None = None
    q: list[tuple[list[float], list[float]]] = field(default_factory=list)
    last_state: dict[str, bytes] = field(default_factory=dict)

    def learned(self, content: dict[str, Any]) -> None:
        """A learning bundle: each row's reward; its q-values too while its UAV is the lowest-numbered."""
        for row in content["rows"]:
            k = int(row["uav"])
            if k not in self.rewards:
                self.rewards[k] = {"train": [], "test": []}
                if self.q_uav is None or k < self.q_uav:
                    self.q_uav, self.q = k, []
            if row["mode"] in self.rewards[k]:
                self.rewards[k][row["mode"]].append(row["reward"])
            if row["mode"] == "train" and k == self.q_uav:
                self.q.append((row["q_sensor"], row["q_motion"]))


def recorded_content(topic: str, data: bytes) -> dict[str, Any] | None:
    """A recorded message of ours as this schema version reads it (older recordings' per-UAV messages as bundles of
    one row), or None for a channel that is not one of our message keys."""
    cls, parts = message_type(topic), keys.parse(topic)
    if cls is None or parts is None:
        return None
    return upgrade(cls.TYPE, json.loads(data), parts.uavs)


def tally(recording: Recording) -> Tally:
    """One pass over `recording`, decoding only its learning messages."""
    t = Tally()
    for m in recording.iter_messages():
        topic = recording.topic(m)
        row = t.topics.get(topic)
        if row is None:
            row = t.topics[topic] = _Topic(m.channel_id, m.log_time, m.log_time)
        row.count += 1
        row.first_log_time_ns = min(row.first_log_time_ns, m.log_time)
        row.last_log_time_ns = max(row.last_log_time_ns, m.log_time)
        if topic.endswith("/learning"):
            content = recorded_content(topic, m.data)
            if content is not None:
                t.learned(content)
        elif topic.endswith("/world/state"):
            t.last_state[topic] = m.data
    return t


def uav_stream(recording: Recording, k: int) -> list[dict[str, Any]]:
    """UAV k's own stream: each recorded row about it (its sensors, commands, beacons and learning), as the UAV's own
    message (the bundle's header, the row's fields), with its topic and log time, in recorded order."""
    out = []
    for m in recording.iter_messages():
        topic = recording.topic(m)
        parts = keys.parse(topic)
        if parts is None or k not in parts.uavs:
            continue
        content = recorded_content(topic, m.data)
        if content is None:
            continue
        for row in content["rows"]:
            if row["uav"] == k:
                header = {name: content[name] for name in ("step", "seq", "sender", "sim_time")}
                out.append({"topic": topic, "log_time_ns": m.log_time, "type": keys.message_type_name(topic),
                            **header, **row})
    return out


def reward_summary(t: Tally) -> dict[str, dict[str, Any]]:
    """Per UAV: cycles and mean reward in training and test, from its learning messages."""
    out = {}
    for k, by_mode in sorted(t.rewards.items()):
        row: dict[str, Any] = {}
        for mode, rewards in by_mode.items():
            row[f"{mode}_cycles"] = len(rewards)
            row[f"{mode}_mean_reward"] = float(np.mean(rewards)) if rewards else None
        out[str(k)] = row
    return out


def inspect_dict(recording: Recording) -> dict[str, Any]:
    """What `prl inspect` shows of a recording, from one pass over it."""
    t = tally(recording)
    topics = {}
    for topic, row in sorted(t.topics.items()):
        schema = recording.schemas.get(recording.channels[row.channel_id].schema_id)
        topics[topic] = {"schema": schema.name if schema else "", "count": row.count,
                         "first_log_time_ns": row.first_log_time_ns, "last_log_time_ns": row.last_log_time_ns}
    counts = {k: json.loads(v) for k, v in recording.metadata_named("prl.counts").items()}
    return {
        "file": str(recording.path), "parts": [str(p) for p in recording.parts], "complete": recording.complete,
        "stopped_by": recording.stopped_by,
        "messages": sum(row.count for row in t.topics.values()),
        "time_range_ns": [min(r.first_log_time_ns for r in t.topics.values()),
                          max(r.last_log_time_ns for r in t.topics.values())] if t.topics else None,
        "metadata": {r.name: dict(r.metadata) for r in recording.metadata},
        "attachments": [a.name for a in recording.attachments],
        "topics": topics,
        "counts": counts,
        "gaps": {k: v["gaps"] for k, v in counts.items() if v.get("gaps")},
        "rewards": reward_summary(t),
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


def plot_file(recording: Recording, out: Path) -> list[Path]:
    """Reward curves, q-value curves (Figures 3-4) and the last arena snapshot (Figure 2) as PNG files, from one
    pass over the recording."""
    t = tally(recording)
    scenario = recorded_scenario(recording)
    written = []
    learning = {k: by_mode["train"] for k, by_mode in t.rewards.items()}
    if learning:
        length = min(len(v) for v in learning.values())
        if length:
            curves = {f"UAV {k}": np.array(v[:length])[:, None] for k, v in sorted(learning.items())}
            plots.plot_learning_curves(curves, out / "reward.png", f"{scenario.name}: reward per UAV during training",
                                       window=min(50, length))
            written.append(out / "reward.png")
        if t.q:
            for i, (policy, fig) in enumerate((("sensor", "fig3_sensor_q.png"), ("motion", "fig4_motion_q.png"))):
                plots.plot_q_values(np.array([q[i] for q in t.q]), out / fig,
                                    f"{policy} q-values, UAV {min(learning)} (lambda = {scenario.learning.td_lambda:g})")
                written.append(out / fig)
    if t.last_state:
        s = json.loads(list(t.last_state.values())[-1])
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
    from common.zenoh_session import declare_blocking_publisher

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
        cls = message_type(contents.topic(m))
        content = recorded_content(contents.topic(m), m.data)     # older recordings too
        assert content is not None              # `ours` holds messages of our types only
        content["run"] = run
        counts = republished.setdefault(str(content.get("sender")), {})
        if "sent" in content and cls is NodeStats:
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
