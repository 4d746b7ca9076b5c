"""Any policy flies: the policy interface's built-in greedy and random policies and outside classes run as agent
hosts (here on the in-memory bus: the real world and hosts, no router), equal to the same policy driven through
`prl.env` bit for bit; a policy that raises or chooses outside its mask is counted per UAV and the mission goes on;
the team's policies are checked, grouped into processes, and refused where they do not fit."""

from __future__ import annotations

import json
import logging
import threading

import numpy as np
import pytest

from agent.labels import load_labels
from agent.node import run_host
from agent.policies import GreedyPolicy, PolicyError, make_policy, policy_of_process
from common import keys
from common.config import load_scenario
from common.errors import ScenarioError
from common.exact_sum import exact_mean
from common.messages import Limits, NodeStats, WorldState
from common.node import Node
from common.policy_spec import check_policy_state, team_policies
from common.transport import MemoryHub, MemoryTransport
from prl.env import parallel_env
from prl.experiments.teams import PolicyTeam, run_episode
from prl.mission.plan import agent_groups
from prl.mission.supervisor import per_uav_stats
from world.node import run_world, world_node

RUN = "pol"


def fly(scenario, policies_of_groups, folder, timeout_s=120):
    """A lockstep mission on one MemoryHub: the world and one host per (uavs, policy) group, in threads; returns
    the world's result, every WorldState by cycle and each UAV's last NodeStats."""
    hub, stop, log = MemoryHub(), threading.Event(), logging.getLogger("test.policies")
    labels = load_labels(scenario)
    listener = Node(MemoryTransport(hub), RUN, "test", 0, Limits.of(scenario))
    listener.subscribe(keys.world_state(RUN), WorldState)
    listener.subscribe(keys.all_stats(RUN), NodeStats, check_sender=False)
    states, stats, heard = {}, {}, threading.Event()

    def listen():
        while not heard.is_set():
            item = listener.next(0.05)
            if item is not None and isinstance(item.message, WorldState):
                states[item.message.step] = item.message
            elif item is not None:
                stats.update(per_uav_stats(item.message))

    def world():
        with world_node(MemoryTransport(hub), scenario, RUN) as node:
            run_world(scenario, node, stop, log, folder, None, None)

    def host(uavs, policy):
        run_host(scenario, MemoryTransport(hub), RUN, uavs, labels, dict.fromkeys(uavs), {}, stop, log, 0.0, policy)

    threads = [threading.Thread(target=listen), threading.Thread(target=world)]
    threads += [threading.Thread(target=host, args=group) for group in policies_of_groups]
    for t in threads:
        t.start()
    for t in threads[1:]:
        t.join(timeout_s)
        assert not t.is_alive(), "the mission did not end"
    heard.set()
    threads[0].join(10)
    listener.close()
    return json.loads((folder / "world-result.json").read_text()), states, stats


def env_episode(scenario, policy, placement, cycles, mode):
    env = parallel_env(scenario.replace(**{"run.policies": "fuzzy"}), cycles=cycles)
    rewards, _ = run_episode(env, PolicyTeam(policy, mode=mode), scenario.run.seed, placement)
    return rewards


@pytest.mark.parametrize("name, groups", [("paper", [[1], [2], [3]]), ("team10", [list(range(1, 6)),
                                                                                  list(range(6, 11))])])
def test_greedy_agents_equal_the_envs_greedy_team_bit_for_bit(tmp_path, name, groups):
    steps, test_steps = 80, 20
    s = load_scenario(name, {"run.clock": "lockstep", "run.train_steps": steps, "run.test_steps": test_steps,
                             "run.policies": "greedy"})
    result, states, stats = fly(s, [(g, make_policy("greedy", s)) for g in groups], tmp_path)
    train = env_episode(s, "greedy", "train", steps, "train")
    test = env_episode(s, "greedy", "test", test_steps, "test")
    assert [t for t in sorted(states)] == list(range(steps + test_steps))
    assert np.array_equal(np.array([states[t].rewards for t in range(steps)]), train)
    assert np.array_equal(np.array([states[steps + t].rewards for t in range(test_steps)]), test)
    assert result["avg_reward_train"] == exact_mean(train.ravel().tolist(), train.size)
    assert result["avg_reward_test"] == exact_mean(test.ravel().tolist(), test.size)
    assert result["complete"] and all(stats[f"agent-{k}"].policy_errors == 0 for k in range(1, s.world.n_uavs + 1))


class Loads:
    """An outside policy with state: made by name (`tests.inprocess.test_policies:Loads`) and loaded from a file."""

    def act(self, decision):
        return np.zeros(len(decision.uavs), dtype=int)

    def load(self, state):
        self.state = state


class Flaky:
    """An outside policy that raises on every third decision and chooses outside the mask on every fifth."""

    def __init__(self):
        self.calls, self.learned = 0, []

    def act(self, decision):
        self.calls += 1
        if self.calls % 3 == 0:
            raise RuntimeError("a bug in someone's policy")
        actions = np.where(decision.phase == "move", 0, 8) + np.zeros(len(decision.uavs), dtype=int)
        return actions + (100 if self.calls % 5 == 0 else 0)

    def learn(self, uavs, rewards):
        self.learned.append((list(uavs), np.asarray(rewards).copy()))


def test_a_policy_that_raises_or_leaves_its_mask_is_counted_per_uav_and_the_mission_goes_on(tmp_path):
    s = load_scenario("paper", {"run.clock": "lockstep", "run.train_steps": 30, "run.test_steps": 0,
                                "run.policies": "1-2=fuzzy;3=t:Flaky"})
    flaky = Flaky()
    labels_host = [([1], None), ([2], None), ([3], flaky)]
    result, states, stats = fly(s, labels_host, tmp_path)
    decisions = 2 * 30
    failed = sum(1 for c in range(1, decisions + 1) if c % 3 == 0 or c % 5 == 0)
    assert result["complete"] and len(states) == 30
    assert stats["agent-3"].policy_errors == failed and stats["agent-1"].policy_errors == 0
    assert len(flaky.learned) == 30 and all(u == [3] for u, _ in flaky.learned)
    aims = np.array([states[t].aims[2] for t in range(30)])
    assert (aims[[t for t in range(30) if (2 * t + 2) % 3 == 0 or (2 * t + 2) % 5 == 0]] == -1).all()


def test_team_policies_parse_group_and_refuse_what_does_not_fit():
    assert team_policies("fuzzy", 3) == {1: "fuzzy", 2: "fuzzy", 3: "fuzzy"}
    mixed = team_policies("1-2=fuzzy;3=greedy", 3)
    assert mixed == {1: "fuzzy", 2: "fuzzy", 3: "greedy"}
    assert team_policies("greedy;2=examples.mine:Policy", 3) == {1: "greedy", 2: "examples.mine:Policy", 3: "greedy"}
    for bad, why in (("1-4=greedy", "not within"), ("1=greedy;1=random", "twice"), ("bogus", "not a policy"),
                     ("greedy;random", "two policies")):
        with pytest.raises(ScenarioError, match=why):
            team_policies(bad, 3)
    assert agent_groups(list(range(1, 11)), 4, team_policies("1-6=fuzzy;7-10=greedy", 10)) == {
        "host-1-4": [1, 2, 3, 4], "host-5-6": [5, 6], "host-7-10": [7, 8, 9, 10]}
    with pytest.raises(ScenarioError, match="run.policies"):
        load_scenario("paper", {"run.policies": "4=greedy"})
    with pytest.raises(PolicyError, match="cannot import"):
        make_policy("no_such_module:Policy", load_scenario("paper"))
    mixed_plan = load_scenario("paper", {"run.policies": "1-2=fuzzy;3=greedy"})
    assert policy_of_process(mixed_plan, [1, 2]) is None and isinstance(policy_of_process(mixed_plan, [3]), GreedyPolicy)
    for uavs, state, why in (([2, 3], None, "one process hosts UAVs of one policy"),
                             ([3], "s.json", "flies greedy, which loads no state"),
                             ([1], "s.json", "its state is its checkpoint")):
        with pytest.raises(ScenarioError, match=why):
            policy_of_process(mixed_plan, uavs, state)
    with pytest.raises(ScenarioError, match="flies 0 outside policies"):
        check_policy_state(mixed_plan.run.policies, 3, "s.json")
    check_policy_state("1-2=fuzzy;3=a.b:C", 3, "s.json")
    with pytest.raises(PolicyError, match="cannot read it"):
        make_policy("tests.inprocess.test_policies:Loads", load_scenario("paper"), "/nonexistent/state.json")


def test_an_outside_class_is_made_by_name_and_loads_its_saved_state(tmp_path):
    state = tmp_path / "state.json"
    state.write_text('{"weights": [1, 2]}')
    made = make_policy("tests.inprocess.test_policies:Loads", load_scenario("paper"), state)
    assert isinstance(made, Loads) and made.state == {"weights": [1, 2]}
    state.write_text("{broken")
    with pytest.raises(PolicyError, match="cannot read it"):
        make_policy("tests.inprocess.test_policies:Loads", load_scenario("paper"), state)


def test_a_trained_linear_policy_flies_as_hosts_equal_to_its_env_evaluation_bit_for_bit(tmp_path):
    """The policy file's weights (not greedy's), loaded into each host as `prl up --policy-state` loads it: every
    cycle's rewards are those of the same file flown through `prl.env`, which `prl experiment baselines` reports."""
    from agent.linear_policy import GREEDY, LinearPolicy, geometry_of

    steps, test_steps = 60, 20
    s = load_scenario("team10", {"run.clock": "lockstep", "run.train_steps": steps, "run.test_steps": test_steps,
                                 "run.policies": "agent.linear_policy:LinearPolicy"})
    weights = {"align": {**GREEDY["align"], "share": 0.4, "nearer peers": -0.6},
               "move": {**GREEDY["move"], "crowding": -0.3}}
    state = tmp_path / "linear.json"
    state.write_text(json.dumps(LinearPolicy(weights, geometry_of(s)).state()))
    loaded = [make_policy("agent.linear_policy:LinearPolicy", s, state) for _ in range(2)]
    groups = [list(range(1, 6)), list(range(6, 11))]
    result, states, stats = fly(s, list(zip(groups, loaded)), tmp_path)
    train = env_episode(s, LinearPolicy(weights, geometry_of(s)), "train", steps, "train")
    test = env_episode(s, LinearPolicy(weights, geometry_of(s)), "test", test_steps, "test")
    assert not np.array_equal(test, env_episode(s, "greedy", "test", test_steps, "test"))
    assert np.array_equal(np.array([states[t].rewards for t in range(steps)]), train)
    assert np.array_equal(np.array([states[steps + t].rewards for t in range(test_steps)]), test)
    assert result["complete"] and all(stats[f"agent-{k}"].policy_errors == 0 for k in range(1, 11))
