"""Checkpoint files: exact round trip, clear errors, and refusal of one that belongs to another mission."""

import pytest

from agent.checkpoint import Checkpoint, check_fits, load_checkpoint, save_checkpoint
from common.errors import CheckpointError


def _ckpt(scenario, uav=2, run="r1"):
    return Checkpoint.of(scenario, uav, run, 10, 0.1 + 0.2, (1 / 3, 2.0, -1e-300, 5.0), (0.1, 0.2, 0.3, 0.4))


def test_round_trip_keeps_full_precision_and_identity(tmp_path, paper):
    ckpt = _ckpt(paper)
    save_checkpoint(ckpt, tmp_path / "c.json")
    back = load_checkpoint(tmp_path / "c.json")
    assert back == ckpt
    assert (back.uav, back.run, back.seed, back.td_lambda, back.step) == (2, "r1", paper.run.seed, 0.0, 10)
    assert back.fingerprint == paper.fingerprint
    check_fits(back, tmp_path / "c.json", paper, 2, "r1")


@pytest.mark.parametrize("text", ["not json", '{"format": "other"}',
                                  '{"format": "prl-checkpoint", "version": 2, "uav": 1}',
                                  '{"format": "prl-checkpoint", "version": 1, "uav": 1, "scenario": "paper"}'])
def test_malformed_checkpoints_are_rejected(tmp_path, text):
    path = tmp_path / "c.json"
    path.write_text(text)
    with pytest.raises(CheckpointError, match=str(path)):
        load_checkpoint(path)


@pytest.mark.parametrize("change, message", [
    ({"learning.alpha": 0.5}, "uav-2.ckpt.json: does not fit this mission: scenario learning.alpha 0.75 here, "
                              "0.5 in the checkpoint"),
    ({"run.seed": 7}, "scenario run.seed 0 here, 7 in the checkpoint"),
    ({"learning.td_lambda": 0.9}, "scenario learning.td_lambda 0.0 here, 0.9 in the checkpoint"),
])
def test_a_checkpoint_of_another_scenario_is_refused_naming_the_field(tmp_path, paper, change, message):
    path = tmp_path / "uav-2.ckpt.json"
    save_checkpoint(_ckpt(paper.replace(**change)), path)
    with pytest.raises(CheckpointError, match=message.replace(".", r"\.")):
        check_fits(load_checkpoint(path), path, paper, 2, "r1")


def test_a_checkpoint_of_another_uav_or_run_is_refused(tmp_path, paper):
    path = tmp_path / "uav-2.ckpt.json"
    save_checkpoint(_ckpt(paper, uav=3, run="other"), path)
    with pytest.raises(CheckpointError, match="uav 2 here, 3 in the checkpoint; run 'r1' here, 'other' in"):
        check_fits(load_checkpoint(path), path, paper, 2, "r1")


def test_a_checkpoint_with_a_field_it_does_not_know_is_refused(tmp_path, paper):
    import json
    path = tmp_path / "uav-2.ckpt.json"
    save_checkpoint(_ckpt(paper), path)
    path.write_text(json.dumps({**json.loads(path.read_text()), "epsilon_decay": 0.5}))
    with pytest.raises(CheckpointError, match="unknown checkpoint field 'epsilon_decay'"):
        load_checkpoint(path)


def test_a_fresh_mission_refuses_a_recordings_folder_holding_its_run(tmp_path, paper):
    from common.errors import MismatchError
    from prl.mission.folder import claim
    shared = tmp_path / "recordings"
    shared.mkdir()
    (shared / "other-20261216T120000Z.mcap").write_bytes(b"")          # another run's: no objection
    claim(tmp_path / "a", "m1", paper, False, "m1", shared)
    (shared / "m1-20261216T120000Z.mcap").write_bytes(b"")
    with pytest.raises(MismatchError, match="already holds recordings of run m1"):
        claim(tmp_path / "b", "m1", paper, False, "m1", shared)
