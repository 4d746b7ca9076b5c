"""The PettingZoo environment (prl.env): PettingZoo's own API and seed tests, the AEC view, fidelity to
`prl train` bit for bit, out-of-mask actions, rendering, bad input; and the baselines run through it."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from pettingzoo.test import api_test, max_cycles_test, parallel_api_test, parallel_seed_test
from pettingzoo.utils.conversions import parallel_to_aec

from agent.labels import load_labels
from common.config import load_scenario
from common.errors import PrlError, ScenarioError
from prl.env import InvalidActionError, parallel_env
from prl.experiments.runner import evaluate, train_and_test
from prl.experiments.teams import FuzzyTeam, OracleTeam, greedy_heuristic_team, random_heuristic_team, run_episode


@pytest.mark.parametrize("name", ["paper", "team10"])
def test_pettingzoos_parallel_api_and_seed_tests_pass(name):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        parallel_api_test(parallel_env(name, max_cycles=300), num_cycles=1000)
        parallel_seed_test(lambda: parallel_env(name, max_cycles=300), num_cycles=200)


def test_the_aec_view_passes_pettingzoos_api_test():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        api_test(parallel_to_aec(parallel_env("paper", max_cycles=100)), num_cycles=300)


@pytest.mark.parametrize("name", ["paper", "team10", "paper-peers"])
def test_our_fuzzy_team_through_the_env_is_prl_train_bit_for_bit(name):
    """Per-cycle rewards (the team's own and the world's) and final q-values of training, then the greedy test,
    equal the in-process runner `prl train` uses."""
    seed, steps, test_steps = 3, 240, 60
    scenario = load_scenario(name, {"run.train_steps": steps, "run.test_steps": test_steps})
    labels = load_labels(scenario)
    outcome = train_and_test(scenario, labels, [seed], [0.5], steps, test_steps)

    env = parallel_env(scenario)
    team = FuzzyTeam(labels, 0.5)
    world_rewards, _ = run_episode(env, team, seed)
    assert np.array_equal(world_rewards, outcome.train.truth_reward[:, 0])
    assert np.array_equal(np.array(team.rewards), outcome.train.reward[:, 0])
    assert np.array_equal(team.pair.motion.q, outcome.q_motion)
    assert np.array_equal(team.pair.sensor.q, outcome.q_sensor)

    test_env = parallel_env(scenario, cycles=test_steps)
    greedy = FuzzyTeam(labels, 0.0, test=True, q=(outcome.q_motion, outcome.q_sensor))
    test_rewards, _ = run_episode(test_env, greedy, seed, placement="test")
    assert np.array_equal(test_rewards, outcome.test_reward[:, 0])


def test_the_random_team_equals_table1s_before_learning_column():
    scenario = load_scenario("paper", {"run.test_steps": 80})
    seeds = [0, 1, 2]
    before = evaluate(scenario, load_labels(scenario), seeds, None, None, 80)     # (steps, B, N)
    env = parallel_env(scenario, cycles=80)
    for b, seed in enumerate(seeds):
        rewards, _ = run_episode(env, random_heuristic_team(), seed, placement="test")
        assert np.array_equal(rewards, before[:, b])


def test_an_action_outside_the_mask_holds_still_or_aims_at_nothing_and_strict_refuses_it():
    env = parallel_env("paper", max_cycles=5)
    env.reset(seed=1)
    start = env.arena()[0]
    obs, rewards, _, _, infos = env.step({"uav_1": 8, "uav_2": 0, "uav_3": 0})    # a target slot in the move phase
    assert infos["uav_1"]["invalid_action"] and not infos["uav_2"]["invalid_action"]
    after = env.arena()[0]
    assert np.array_equal(after[0], start[0]) and not np.array_equal(after[1], start[1])
    assert obs["uav_1"]["action_mask"][:8].sum() == 0 and obs["uav_1"]["action_mask"][8:].sum() == 6
    _, rewards, _, _, infos = env.step({"uav_1": 3, "uav_2": 8, "uav_3": 9})      # a move in the align phase
    assert infos["uav_1"]["invalid_action"] and rewards["uav_1"] == 0.0 and env.aims[0] == -1
    assert rewards["uav_2"] > 0.0

    strict = parallel_env("paper", max_cycles=5, strict=True)
    strict.reset(seed=1)
    with pytest.raises(InvalidActionError, match=r"uav_2: action 11 is not valid in the move phase"):
        strict.step({"uav_1": 0, "uav_2": 11, "uav_3": 0})


def test_max_cycles_counts_steps_as_pettingzoo_means_and_cycles_counts_paper_cycles():
    import prl.env

    max_cycles_test(prl.env)            # PettingZoo's own test of the convention, parallel and AEC
    for kwargs, steps in (({"max_cycles": 5}, 5), ({"cycles": 5}, 10), ({}, 2 * 1500)):
        env = parallel_env("paper", **kwargs)
        env.reset(seed=0)
        taken = 0
        while env.agents:
            env.step({a: 0 if env.phase == "move" else 8 for a in env.agents})
            taken += 1
        assert taken == steps, kwargs
    with pytest.raises(PrlError, match="give one"):
        parallel_env("paper", max_cycles=4, cycles=2)


def test_move_action_i_flies_to_angle_2_pi_i_over_8_on_the_move_step_circle_clamped_into_the_arena():
    env = parallel_env("paper", cycles=2)
    env.reset(seed=0)
    step, side = env.scenario.model.move_step, env.scenario.world.arena_side
    own = env.arena()[0]
    angles = 2 * np.pi * np.arange(8) / 8
    expected = np.clip(own[:, None] + step * np.stack([np.cos(angles), np.sin(angles)], axis=-1), 0.0, side)
    assert np.allclose(env.candidates(), expected, rtol=0, atol=1e-12)


def test_episodes_truncate_after_max_cycles_and_flag_rerandomisation():
    env = parallel_env("paper", cycles=60)     # the paper re-places everything every 50 cycles
    env.reset(seed=0)
    flagged, steps = [], 0
    while env.agents:
        _, _, terms, truncs, infos = env.step({a: 0 if env.phase == "move" else 8 for a in env.agents})
        steps += 1
        flagged += [env.cycle for a, i in infos.items() if a == "uav_1" and i["rerandomized"]]
        assert not any(terms.values())
    assert steps == 120 and all(truncs.values()) and flagged == [50]


def test_render_gives_the_arena_as_an_rgb_array_and_state_is_in_its_space():
    env = parallel_env("team10", max_cycles=3, render_mode="rgb_array")
    env.reset(seed=0)
    image = env.render()
    assert image.dtype == np.uint8 and image.ndim == 3 and image.shape[2] == 3 and image.std() > 0
    assert env.state_space.contains(env.state())


def test_a_broken_scenario_or_override_raises_our_clear_error(tmp_path):
    with pytest.raises(ScenarioError, match="world.n_uavs"):
        parallel_env("paper", overrides={"world.n_uavs": 0})
    with pytest.raises(ScenarioError, match="no_such_field"):
        parallel_env("paper", overrides={"world.no_such_field": 1})
    with pytest.raises(ScenarioError, match=r"run.clock: prl.env.parallel_env cannot honour"):
        parallel_env("paper", overrides={"clock": "lockstep"})        # the distributed runtime's field
    bad = tmp_path / "bad.toml"
    bad.write_text("[world\n")
    with pytest.raises(ScenarioError, match="not valid TOML"):
        parallel_env(str(bad))


@pytest.mark.parametrize("team", [greedy_heuristic_team(), OracleTeam()], ids=lambda t: t.name)
def test_the_heuristic_baselines_beat_a_random_team(team):
    env = parallel_env("paper", cycles=150)
    random_rewards = [run_episode(env, random_heuristic_team(), s, "test")[0].mean() for s in range(3)]
    team_rewards = [run_episode(env, team, s, "test")[0].mean() for s in range(3)]
    assert np.mean(team_rewards) > 1.5 * np.mean(random_rewards)


def test_our_fuzzy_team_through_the_env_equals_the_runner_under_beacon_loss_too():
    scenario = load_scenario("paper", {"link.beacon_loss": 0.5, "run.train_steps": 120})
    labels = load_labels(scenario)
    outcome = train_and_test(scenario, labels, [2], [0.0], 120, 1)
    team = FuzzyTeam(labels, 0.0)
    run_episode(parallel_env(scenario), team, 2)
    assert np.array_equal(np.array(team.rewards), outcome.train.reward[:, 0])
    assert np.array_equal(team.pair.motion.q, outcome.q_motion)


def _placement(env):
    return env.arena()[0].copy()


def test_a_seeded_reset_repeats_exactly_and_an_unseeded_one_continues_the_envs_own_stream():
    """As Gymnasium's envs: reset(seed) starts the env's stream (placements and sampled actions repeat), reset()
    takes its next seed, so every new episode differs, the same way after the same seed; a fresh env never seeded
    draws fresh entropy (two copies differ from the start)."""
    a, b = (parallel_env("paper", cycles=3) for _ in range(2))
    firsts = []
    for env in (a, b):
        observations, _ = env.reset(seed=3)
        firsts.append((_placement(env), [env.action_space(x).sample(observations[x]["action_mask"])
                                         for x in env.agents]))
    assert np.array_equal(firsts[0][0], firsts[1][0]) and firsts[0][1] == firsts[1][1]
    a.reset()
    b.reset()
    assert np.array_equal(_placement(a), _placement(b)) and not np.array_equal(_placement(a), firsts[0][0])
    a.reset()
    assert not np.array_equal(_placement(a), _placement(b))
    fresh = [parallel_env("paper", cycles=3) for _ in range(2)]
    for env in fresh:
        env.reset()
    assert not np.array_equal(_placement(fresh[0]), _placement(fresh[1]))


def test_the_docs_random_team_prints_the_figure_the_docs_state():
    import re
    from pathlib import Path

    text = (Path(__file__).resolve().parents[2] / "docs" / "env.md").read_text()
    code = re.search(r"```python\n(from prl.env import parallel_env\n.*?)```", text, re.S).group(1)
    stated = float(re.search(r"\(prints `random team: ([0-9.]+) reward per UAV-cycle`", text).group(1))
    printed = []
    exec(compile(code, "docs/env.md", "exec"), {"print": printed.append})
    got = float(re.search(r"random team: ([0-9.]+)", printed[0]).group(1))
    assert abs(got - stated) <= 0.0015, (got, stated)     # the figure to its printed digits, on any x86-64 CPU


def test_a_uav_that_senses_no_target_aims_at_nothing_and_no_mask_is_ever_all_zero():
    """team300 senses within a finite range (here 0.6 units, so that many UAVs sense no target in the align phase).
    Their one valid action is to aim at nothing (8 + K), never an empty mask; a strict env takes it, and random
    valid actions never raise."""
    from common.decision import aim_nothing

    env = parallel_env("team300", {"world.sensing_range": 0.6, "world.camera_range": 0.5}, cycles=10, strict=True)
    observations, _ = env.reset(seed=1)
    nothing, blind = aim_nothing(env.k_slots), 0
    while env.agents:
        masks = np.stack([observations[a]["action_mask"] for a in env.agents])
        assert masks.any(axis=1).all()
        if env.phase == "align":
            sensed = masks[:, 8:nothing].any(axis=1)
            assert np.array_equal(masks[:, nothing] == 1, ~sensed)
            blind += int((~sensed).sum())
        actions = {a: env.action_space(a).sample(observations[a]["action_mask"]) for a in env.agents}
        observations, _, _, _, infos = env.step(actions)
        assert not any(i["invalid_action"] for i in infos.values())
    assert blind > 0, "no UAV sensed nothing: the test did not reach its case"


@pytest.mark.parametrize("wrapper", ["black_death_v3", "frame_stack_v1", "normalize_obs_v0", "flatten_v0"])
def test_supersuits_observation_wrappers_take_the_flat_observation(wrapper):
    """`flat=True`: each observation is the float32 vector (a Box), its mask in the infos, so SuperSuit's
    observation wrappers apply (on the Dict they raise); every observation they give fits their space."""
    import supersuit

    env = getattr(supersuit, wrapper)(parallel_env("paper", max_cycles=10, flat=True))
    observations, infos = env.reset(seed=0)
    for step in range(1, 11):                   # black_death keeps every agent listed: the truncation ends it
        assert all(env.observation_space(a).contains(o) for a, o in observations.items())
        actions = {a: env.action_space(a).sample(infos[a]["action_mask"]) for a in observations}
        observations, _, _, truncations, infos = env.step(actions)
        if all(truncations.values()):
            break
    assert step == 10


def test_supersuits_autoreset_starts_every_episode_in_a_new_world():
    """SuperSuit's vector path resets each finished episode with seed=None: each new episode is a new world."""
    import supersuit

    vec = supersuit.concat_vec_envs_v1(supersuit.pettingzoo_env_to_vec_env_v1(parallel_env("paper", max_cycles=2)),
                                       1, num_cpus=0, base_class="gymnasium")
    observations, _ = vec.reset(seed=0)
    starts = [np.asarray(observations["observation"]).copy()]
    for _ in range(6):
        observations, _, _, truncations, _ = vec.step(np.zeros(vec.num_envs, dtype=np.int64))
        if truncations.all():
            starts.append(np.asarray(observations["observation"]).copy())
    assert len(starts) == 4
    assert all(not np.array_equal(a, b) for i, a in enumerate(starts) for b in starts[i + 1:])


@pytest.mark.parametrize("name, overrides", [("paper", {}), ("team10", {}), ("paper", {"link.beacon_loss": 0.5})])
def test_env_b_of_a_vector_equals_a_single_env_seeded_s_plus_b_bit_for_bit_over_episodes(name, overrides):
    """Random valid actions (some invalid ones too), three episodes with autoreset: every observation, mask, reward,
    truncation, state and decision's peer announcements of env b equal a `parallel_env` reset with seed S + b, then
    reset with no seed (beacons lost too)."""
    from prl.env import vector_env

    envs, seed, cycles = 3, 11, 4
    vec = vector_env(name, num_envs=envs, seed=None, cycles=cycles, overrides=overrides)
    singles = [parallel_env(name, cycles=cycles, overrides=overrides) for _ in range(envs)]
    obs, infos = vec.reset(seed=seed)
    single_obs = [env.reset(seed=seed + b)[0] for b, env in enumerate(singles)]
    rng = np.random.default_rng(0)
    for step in range(3 * 2 * cycles):
        for b, env in enumerate(singles):
            for k, agent in enumerate(env.possible_agents):
                assert np.array_equal(obs[b, k], single_obs[b][agent]["observation"]), (step, b, k)
                assert np.array_equal(infos["action_mask"][b, k], single_obs[b][agent]["action_mask"]), (step, b, k)
            assert np.array_equal(vec.state()[b], env.state()), (step, b)
            rows = slice(b * env.n, (b + 1) * env.n)
            assert np.array_equal(vec.decision().announced[rows], env.announced()), (step, b)
        masks = infos["action_mask"]
        actions = np.array([[rng.choice(np.flatnonzero(m)) if rng.random() > 0.1 else 0 for m in row] for row in masks])
        obs, rewards, terminations, truncations, infos = vec.step(actions)
        for b, env in enumerate(singles):
            acted = {agent: int(actions[b, k]) for k, agent in enumerate(env.possible_agents)}
            single_obs[b], r, _, t, i = env.step(acted)
            assert [r[a] for a in env.possible_agents] == rewards[b].tolist(), (step, b)
            assert [i[a]["invalid_action"] for a in env.possible_agents] == infos["invalid_action"][b].tolist()
            assert [t[a] for a in env.possible_agents] == truncations[b].tolist()
            if not env.agents:                              # autoreset, as the vector's: the next seed of its own
                single_obs[b] = env.reset()[0]
        assert not terminations.any()


def test_a_vectors_invalid_action_is_named_with_its_env_and_uav():
    from prl.env import InvalidActionError, vector_env

    vec = vector_env("paper", num_envs=2, seed=0, strict=True)
    actions = np.zeros((2, 3), dtype=np.int64)
    actions[1, 2] = 15
    with pytest.raises(InvalidActionError, match=r"env 1, uav_3: action 15 is not valid in the move phase"):
        vec.step(actions)
    with pytest.raises(PrlError, match=r"expected integers of shape \(2, 3\)"):
        vec.step(np.zeros((2, 2), dtype=np.int64))


def test_lost_beacons_announce_nothing_and_a_lossless_link_announces_every_peers_aim():
    """Every beacon lost: no peer is ever counted. None lost: a UAV's counts are its peers' tracked sets."""
    for loss, check in ((1.0, lambda counts, peers: not counts.any()), (0.0, np.array_equal)):
        env = parallel_env("paper", cycles=5, overrides={"link.beacon_loss": loss})
        env.reset(seed=1)
        team = greedy_heuristic_team()
        team.reset(env, 1)
        for _ in range(6):
            env.step(team.act(env))
        tracked, ids = env.tracked_by_target(), env.sensed().target_ids
        peers = np.stack([tracked[[j for j in range(env.n) if j != k]].sum(axis=0)[ids[k]] for k in range(env.n)])
        assert tracked.any() and check(env.announced(), peers)
