"""Checkpoint files: exact round trip and clear errors."""

import pytest

from agent.checkpoint import Checkpoint, load_checkpoint, save_checkpoint
from common.errors import CheckpointError


def test_round_trip_keeps_full_precision(tmp_path):
    ckpt = Checkpoint(uav=2, scenario="paper", seed=3, td_lambda=0.5, step=10, epsilon=0.1 + 0.2,
                      q_motion=(1 / 3, 2.0, -1e-300, 5.0), q_sensor=(0.1, 0.2, 0.3, 0.4))
    save_checkpoint(ckpt, tmp_path / "c.json")
    assert load_checkpoint(tmp_path / "c.json") == ckpt


@pytest.mark.parametrize("text", ["not json", '{"format": "other"}',
                                  '{"format": "prl-checkpoint", "version": 1, "uav": 1}'])
def test_malformed_checkpoints_are_rejected(tmp_path, text):
    path = tmp_path / "c.json"
    path.write_text(text)
    with pytest.raises(CheckpointError, match=str(path)):
        load_checkpoint(path)
