"""Recording without a mission: derived content as JSON numbers, a large team's compact scene, and the exact loss
count of a recording across restarts of publishers and recorder."""

from __future__ import annotations

import json
from importlib import resources
from pathlib import Path

import jsonschema
import numpy as np

from common import keys
from prl.recording.reading import read_mcap
from prl.runtime.launch import prl_command

PRL = prl_command()
CYCLES_TRAIN, CYCLES_TEST = 950, 50


def test_numpy_values_in_derived_content_are_written_as_json_numbers(tmp_path):
    import numpy as np

    from prl.recording.writer import McapLog
    log = McapLog(tmp_path / "x.mcap", None)
    log.write("/t", "prl.X", b"{}", {"a": np.float64(1.5), "b": np.int64(2), "c": np.arange(2)}, 1, 1)
    log.finish()
    contents = read_mcap(tmp_path / "x.mcap")
    assert [json.loads(m.data) for m in contents.messages] == [{"a": 1.5, "b": 2, "c": [0, 1]}]


def test_the_scene_of_a_large_team_is_compact_and_valid():
    """Above DETAILED_UP_TO UAVs the scene holds one entity per kind of thing (what Foxglove draws quickly at 1000
    UAVs), every one valid against the official schema, with every UAV, target, cone and tracked pair in it."""
    from common.config import load_scenario
    from common.messages import WorldState
    from prl.recording.scene import scene_update

    s = load_scenario("team300")
    rng = np.random.default_rng(0)
    n, t = s.world.n_uavs, s.world.n_targets
    state = WorldState(run="r", sender="world", step=0, seq=0, sim_time=0.0, wall_time=0.0, mode="train", episode=0,
                       uav_pos=rng.uniform(0, s.world.arena_side, (n, 2)), target_pos=rng.uniform(0, 1, (t, 2)),
                       target_values=np.ones(t), aims=np.arange(n) % t, tracked_uavs=np.array([0, 0, 5]),
                       tracked_targets=np.array([1, 2, 3]), rewards=np.zeros(n), live=np.ones(n, dtype=bool))
    scene = scene_update(state, s, 0)
    official = json.loads(resources.files("prl.recording.foxglove_schemas").joinpath("SceneUpdate.json").read_text())
    jsonschema.validate(scene, official)
    by_id = {e["id"]: e for e in scene["entities"]}
    assert set(by_id) == {"arena", "targets", "uavs", "cones", "rays"}
    assert len(by_id["uavs"]["spheres"]) == n and len(by_id["targets"]["cubes"]) == t
    assert len(by_id["cones"]["lines"][0]["points"]) == 4 * n and len(by_id["rays"]["lines"][0]["points"]) == 6


def _write_recording(path: Path, messages: list[tuple[str, int, float, dict]], finish: bool = True) -> None:
    """An MCAP file holding `messages` (key, seq, publish wall time in s, content); unfinished if not `finish`."""
    from mcap.writer import Writer

    with open(path, "wb") as f:
        writer = Writer(f, use_chunking=finish)    # an unfinished file keeps what it wrote outside chunks
        writer.start()
        channels: dict[str, int] = {}
        for key, seq, t, content in messages:
            if key not in channels:
                channels[key] = writer.register_channel(key, "json", 0)
            writer.add_message(channels[key], int(t * 1e9), json.dumps(content).encode(), int(t * 1e9), seq)
        if finish:
            writer.finish()


def test_the_loss_of_a_recording_is_counted_exactly_across_restarts_of_publishers_and_recorder(tmp_path):
    """A world started twice and a recorder started twice (its first file damaged): each start's messages are
    counted against that start's last report, recorded or heard live; derived channels do not count."""
    from prl.recording.loss import exact_loss, report_of

    run, sensors, cmd = "r", keys.sensors("r", 1), keys.cmd("r", 2)
    stats = keys.stats(run, "world", 0)

    def report(seq: int, t: float, sent: dict[str, int]) -> tuple[str, int, float, dict]:
        return stats, seq, t, {"seq": seq, "wall_time": t, "sent": sent, "sender": "world"}

    first_file = [*[(sensors, s, 1.0 + s, {}) for s in range(5)], report(0, 5.5, {sensors: 6}),
                  ("/scene", 0, 5.6, {})]
    second_file = [*[(sensors, s, 1.0 + s, {}) for s in range(7, 12)], report(1, 9.5, {sensors: 10, stats: 1}),
                   # the world's second start: seq 3 and its tail seq 7 lost; its later report heard live only
                   *[(sensors, s, 20.0 + s, {}) for s in (0, 1, 2, 4, 5, 6)], report(0, 30.0, {sensors: 8}),
                   *[(cmd, s, 2.0 + s, {}) for s in (0, 1, 3)]]          # no report of agent 2: its gap counts
    _write_recording(tmp_path / "a.mcap", first_file, finish=False)
    _write_recording(tmp_path / "b.mcap", second_file)
    heard = {"world": [report_of(stats, 1, 35.0, {sensors: 8, stats: 1})]}
    lost = exact_loss([tmp_path / "a.mcap", tmp_path / "b.mcap"], run, heard)
    # start 1: seqs 5 and 6 (its seqs 10, 11 came after its last report but show nothing else missing);
    # start 2: seqs 3 and 7; its stats seq 1 was heard but never recorded; agent 2: seq 2
    assert lost == {sensors: 4, stats: 1, cmd: 1}
    assert exact_loss([tmp_path / "b.mcap"], run, heard)[sensors] == 4 + 5       # without the damaged file
