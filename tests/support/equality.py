"""The bit-for-bit check of a distributed mission against the in-process runner, shared by the host tests."""

from __future__ import annotations

import json
import tempfile
from pathlib import Path

import numpy as np

from agent.labels import load_labels
from common.config import Scenario
from common.messages import WorldState
from prl.experiments.runner import RunBatch, evaluate
from prl.experiments.train import run_train


def assert_equals_runner(scenario: Scenario, states: dict[int, WorldState], checkpoints: Path, result: Path) -> None:
    """Every cycle's positions and world rewards (`states` by step), every UAV's final q-values (its checkpoint in
    `checkpoints`) and the world's averages (`result`, its world-result.json) are the in-process runner's."""
    steps, test_steps = scenario.run.train_steps, scenario.run.test_steps
    labels = load_labels(scenario)
    team = RunBatch(scenario, labels, [scenario.run.seed], [scenario.learning.td_lambda])
    for t in range(steps):
        team.cycle()
        assert np.array_equal(states[t].uav_pos, team.world.state.uav_pos[0]), f"positions differ at cycle {t}"
        assert np.array_equal(states[t].rewards, team.truth_reward[0]), f"world rewards differ at cycle {t}"
    test = evaluate(scenario, labels, [scenario.run.seed], team.agents.motion.q, team.agents.sensor.q, test_steps)
    for i in range(test_steps):
        assert np.array_equal(states[steps + i].rewards, test[i, 0]), f"test rewards differ at test cycle {i}"
    for k in range(1, scenario.world.n_uavs + 1):
        ckpt = json.loads((checkpoints / f"uav-{k}.ckpt.json").read_text())
        assert ckpt["q_motion"] == team.agents.motion.q[k - 1].tolist(), f"UAV {k}: q_motion differs"
        assert ckpt["q_sensor"] == team.agents.sensor.q[k - 1].tolist(), f"UAV {k}: q_sensor differs"
    with tempfile.TemporaryDirectory() as folder:
        reference = run_train(scenario, Path(folder))
    world = json.loads(result.read_text())
    assert world["avg_reward_train"] == reference["avg_reward_train"]    # the same bits: both sum exactly
    assert world["avg_reward_test"] == reference["avg_reward_test"]
