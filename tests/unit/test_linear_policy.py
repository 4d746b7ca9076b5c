"""The shared linear policy and its training: at the greedy weights it is the greedy policy, action for action; its
policy file loads, refuses what does not fit and the mission geometry it was not trained on; `prl train-policy`
writes a file that `prl experiment baselines --trained` tests beside the other teams, with paired differences; the
cross-entropy search improves on its start."""

from __future__ import annotations

import json
import subprocess

import numpy as np
import pytest

from agent.linear_policy import GREEDY, KIND, LinearPolicy, geometry_of
from agent.policies import PolicyError, make_policy
from common.config import load_scenario
from prl.env import parallel_env
from prl.experiments.train_policy import train_linear
from prl.experiments.training_plan import TrainingPlan
from prl.runtime.launch import prl_command

LINEAR = "agent.linear_policy:LinearPolicy"


@pytest.mark.parametrize("name", ["paper", "team300"])
def test_at_the_greedy_weights_it_chooses_what_greedy_chooses(name):
    scenario = load_scenario(name)
    env = parallel_env(scenario, cycles=8)
    greedy, linear = make_policy("greedy", scenario), LinearPolicy(GREEDY, geometry_of(scenario))
    env.reset(seed=4)
    while env.agents:
        decision = env.decision()
        chosen = greedy.act(decision)
        assert np.array_equal(linear.act(decision), chosen), (env.cycle, env.phase)
        env.step({f"uav_{k}": int(a) for k, a in zip(decision.uavs, chosen)})


def test_a_policy_file_round_trips_and_refuses_what_does_not_fit(tmp_path):
    scenario = load_scenario("paper")
    weights = {"align": {**GREEDY["align"], "nearer peers": -0.5}, "move": GREEDY["move"]}
    policy = LinearPolicy(weights, geometry_of(scenario), {"note": "test"})
    path = tmp_path / "p.json"
    path.write_text(json.dumps(policy.state()))
    made = make_policy(LINEAR, scenario, path)
    assert made.state() == policy.state() and made.state()["kind"] == KIND
    for broken, named in ((dict(policy.state(), kind="other"), "not a prl.shared-linear"),
                          (dict(policy.state(), version=9), "version 9"),
                          (dict(policy.state(), move={"cone share": 1.0}), "move: expected the weights"),
                          (dict(policy.state(), align={**weights["align"], "share": "x"}), "align.share: 'x'"),
                          (dict(policy.state(), geometry={**geometry_of(scenario), "model.d_floor": None}),
                           "geometry.model.d_floor: None")):
        path.write_text(json.dumps(broken))
        with pytest.raises(PolicyError, match=named):
            make_policy(LINEAR, scenario, path)
    path.write_text(json.dumps(policy.state()))
    with pytest.raises(PolicyError, match=r"world.camera_fov_deg 60.0 \(the mission: 90.0\)"):
        make_policy(LINEAR, load_scenario("paper", {"world.camera_fov_deg": 90.0}), path)
    with pytest.raises(PolicyError, match="no policy file loaded: give --policy-state FILE"):
        make_policy(LINEAR, scenario)


def test_the_search_improves_on_the_greedy_start():
    """Two generations on few worlds: the second's mean scores above the first's (the greedy weights) on its own
    worlds, a margin that is a fifth of what the full search gains (docs/training.md)."""
    policy = train_linear(load_scenario("paper"), TrainingPlan(generations=3, population=12, elite=3, envs=6,
                                                               cycles=40))
    history = policy.trained["generations"]
    assert history[-1]["elite_reward"] > history[0]["mean_reward"] + 0.5, history
    assert policy.weights != GREEDY


def test_train_policy_writes_a_file_baselines_tests_beside_the_others_and_refuses_a_bad_one(tmp_path):
    prl = prl_command()
    out = tmp_path / "small.policy.json"
    done = subprocess.run([*prl, "train-policy", "--generations", "2", "--population", "4", "--elite", "2", "--envs",
                           "2", "--cycles", "10", "--out", str(out)], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert json.loads(out.read_text())["kind"] == KIND and out.with_suffix(".png").stat().st_size > 1000
    done = subprocess.run([*prl, "experiment", "baselines", "--runs", "2", "--steps", "10", "--set",
                           "run.test_steps=10", "--jobs", "1", "--trained", str(out), "--out", str(tmp_path / "b")],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    data = json.loads((tmp_path / "b" / "baselines.json").read_text())
    assert len(data["policies"]["linear (small)"]["reward"]) == 2
    assert "reward − greedy (paired)" in (tmp_path / "b" / "baselines.md").read_text()
    out.write_text("{}")
    done = subprocess.run([*prl, "experiment", "baselines", "--runs", "2", "--trained", str(out)],
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 2 and f"--trained {out}: not a prl.shared-linear policy file" in done.stderr
    done = subprocess.run([*prl, "train-policy", "--elite", "30"], capture_output=True, text=True, timeout=60)
    assert done.returncode == 2 and "--elite 30: more than the population (24)" in done.stderr
