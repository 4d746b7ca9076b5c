"""Any policy flies: the policy interface's built-in greedy and random policies and outside classes run as agent
hosts (here on the in-memory bus: the real world and hosts, no router), equal to the same policy driven through
`prl.env` bit for bit; a policy that raises or chooses outside its mask is counted per UAV and the mission goes on;
the team's policies are checked, grouped into processes, and refused where they do not fit."""

from __future__ import annotations

import json
import threading

import numpy as np
import pytest

from common import keys
from common.config import load_scenario
from common.messages import Limits, WorldState
from prl.env import parallel_env
from prl.experiments.teams import PolicyTeam, run_episode

RUN = "pol"


def env_episode(scenario, policy, placement, cycles, mode):
    env = parallel_env(scenario.replace(**{"run.policies": "fuzzy"}), cycles=cycles)
    rewards, _ = run_episode(env, PolicyTeam(policy, mode=mode), scenario.run.seed, placement)
    return rewards


@pytest.mark.parametrize("name, hosts", [("paper", ["1", "2", "3"]), ("team10", ["1-5", "6-10"])])
def test_greedy_agents_over_zenoh_equal_the_envs_greedy_team_bit_for_bit(tmp_path, name, hosts):
    """The real processes on a router: a world and `prl agent --policy greedy` processes (lone agents, or two hosts
    of five); every cycle's positions and rewards are the env's greedy team's."""
    from tests.support.cluster import client_session, cluster
    from tests.support.traffic import collect

    steps, test_steps = 40, 10
    args = [name, "--clock", "lockstep", "--steps", str(steps), "--set", f"run.test_steps={test_steps}",
            "--policy", "greedy"]
    s = load_scenario(name, {"run.clock": "lockstep", "run.train_steps": steps, "run.test_steps": test_steps,
                             "run.policies": "greedy"})
    states, lock = [], threading.Lock()
    with cluster(tmp_path) as c:
        c.router()
        with client_session(c.endpoint) as session:
            sub = collect(session, keys.world_state(RUN), WorldState, Limits.of(s), states, lock)
            common = ["--run", RUN, "--connect", c.endpoint, *args]
            world = c.start("world", "world", *common, "--out", str(tmp_path / "out"))
            agents = [c.start(f"agents-{uavs}", "agent", *common, "--uav", uavs) for uavs in hosts]
            assert c.wait(world, 120) == 0, c.log("world")[-2000:]
            for proc in agents:
                assert c.wait(proc, 30) == 0
            sub.undeclare()
    by_step = {m.step: m for _, m in states}
    train = env_episode(s, "greedy", "train", steps, "train")
    test = env_episode(s, "greedy", "test", test_steps, "test")
    env = parallel_env(s.replace(**{"run.policies": "fuzzy"}), cycles=steps)
    team = PolicyTeam("greedy", mode="train")
    env.reset(seed=s.run.seed)
    team.reset(env, s.run.seed)
    for t in range(steps):
        for _ in range(2):
            env.step(team.act(env))
        assert np.array_equal(by_step[t].uav_pos, env.arena()[0]), f"positions differ at cycle {t}"
    assert np.array_equal(np.array([by_step[t].rewards for t in range(steps)]), train)
    assert np.array_equal(np.array([by_step[steps + t].rewards for t in range(test_steps)]), test)


def test_an_agent_planned_with_another_policy_is_refused_and_up_names_every_uavs_policy(tmp_path):
    from tests.support.cluster import PRL, cluster

    with cluster(tmp_path) as c:
        c.router()
        common = ["--run", RUN, "--connect", c.endpoint, "paper", "--clock", "lockstep", "--steps", "20"]
        world = c.start("world", "world", *common, "--policy", "3=greedy", "--out", str(tmp_path / "w"))
        fuzzy = c.start("agent-3", "agent", *common, "--uav", "3")          # planned greedy, flies fuzzy
        assert c.wait(fuzzy, 60) == 2 and "run.policies" in c.log("agent-3"), c.log("agent-3")[-2000:]
        mixed = c.start("agents-2-3", "agent", *common, "--policy", "3=greedy", "--uav", "2-3")
        assert c.wait(mixed, 60) == 2 and "one process hosts UAVs of one policy" in c.log("agents-2-3")
        world.kill()
    import subprocess

    out = tmp_path / "up"
    done = subprocess.run([*PRL, "up", "paper", "--clock", "lockstep", "--steps", "30", "--set", "run.test_steps=5",
                           "--policy", "1-2=fuzzy", "--policy", "3=greedy", "--no-record", "--out", str(out)],
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-3000:]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["policies"] == {"1": "fuzzy", "2": "fuzzy", "3": "greedy"} and summary["complete"]
    assert set(summary["q"]) == {"1", "2"} and summary["policy_errors"] == {"1": 0, "2": 0, "3": 0}
    assert "policies 1-2=fuzzy;3=greedy" in done.stderr


def test_the_outside_example_trains_on_the_env_flies_over_zenoh_recorded_and_prints_its_table(tmp_path):
    import os
    import subprocess
    import sys
    from pathlib import Path

    docs = Path(__file__).resolve().parents[2] / "docs"
    env = {**os.environ, "PYTHONPATH": str(docs)}
    done = subprocess.run([sys.executable, str(docs / "examples" / "mine.py"), "--episodes", "3", "--cycles", "100",
                           "--steps", "60", "--test-steps", "20", "--out", str(tmp_path)], capture_output=True,
                          text=True, env=env, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    rows = {line.split("|")[1].strip(): [float(x) for x in line.split("|")[2:5]]
            for line in done.stdout.splitlines() if line.startswith("| ") and not line.startswith("| policy")}
    assert set(rows) == {"mine (trained on prl.env)", "random", "greedy", "fuzzy (the paper's learner)"}
    assert rows["mine (trained on prl.env)"][1] > 2 * rows["random"][1]        # it learned something on the env
    summary = json.loads((tmp_path / "policy" / "summary.json").read_text())
    assert summary["policies"] == {str(k): "examples.mine:Policy" for k in (1, 2, 3)} and summary["complete"]
    assert sum(summary["policy_errors"].values()) == 0 and list((tmp_path / "policy").glob("*.mcap"))
    state = json.loads((tmp_path / "mine.policy.json").read_text())
    assert set(state["weights"]) == {"move", "align"}


def test_a_trained_policy_file_flown_by_prl_up_in_lockstep_scores_its_env_evaluation_bit_for_bit(tmp_path):
    """`prl up --policy agent.linear_policy:LinearPolicy --policy-state FILE --clock lockstep`, FILE the policy
    docs/training.md trained: the mission's average rewards are those of the same file flown through `prl.env`."""
    import subprocess
    from pathlib import Path

    from agent.linear_policy import LinearPolicy
    from common.exact_sum import exact_mean
    from prl.runtime.launch import prl_command

    policy_file = Path(__file__).resolve().parents[2] / "docs" / "training" / "paper.policy.json"
    steps, test_steps = 40, 20
    done = subprocess.run([*prl_command(), "up", "--clock", "lockstep", "--steps", str(steps), "--set",
                           f"run.test_steps={test_steps}", "--policy", "agent.linear_policy:LinearPolicy",
                           "--policy-state", str(policy_file), "--out", str(tmp_path)], capture_output=True, text=True,
                          timeout=300)
    assert done.returncode == 0, done.stderr[-3000:]
    summary = json.loads((tmp_path / "summary.json").read_text())
    s = load_scenario("paper", {"run.train_steps": steps, "run.test_steps": test_steps})
    policy = LinearPolicy()
    policy.load(json.loads(policy_file.read_text()))
    train = env_episode(s, policy, "train", steps, "train")
    test = env_episode(s, policy, "test", test_steps, "test")
    assert summary["avg_reward_train"] == exact_mean(train.ravel().tolist(), train.size)
    assert summary["avg_reward_test"] == exact_mean(test.ravel().tolist(), test.size)
