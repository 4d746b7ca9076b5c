"""World dynamics: arena bounds, fleeing, actuator limit, and reward sanity for arbitrary placements."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from common.observation import ALIGN, MOVE
from common.rng import make_rng
from prl.experiments.runner import RunBatch
from world.dynamics import World
from world.sensors import ground_truth, observe

coords = arrays(float, (3, 2), elements=st.floats(0.0, 2.0))
target_coords = arrays(float, (6, 2), elements=st.floats(0.0, 2.0))
far_coords = arrays(float, (3, 2), elements=st.floats(-50.0, 50.0))


@settings(max_examples=60, deadline=None)
@given(uavs=coords, targets=target_coords, goals=far_coords, seed=st.integers(0, 2**32))
def test_positions_stay_in_arena_and_rewards_are_sane(paper, labels, uavs, targets, goals, seed):
    team = RunBatch(paper, labels, [seed], [0.5])
    s = team.world.state
    s.uav_pos[0], s.target_pos[0] = uavs, targets
    for _ in range(3):
        team.world.move(goals[None])
        side = paper.world.arena_side
        assert s.uav_pos.min() >= 0 and s.uav_pos.max() <= side
        assert s.target_pos.min() >= 0 and s.target_pos.max() <= side
        rewards = team.cycle()
        assert np.isfinite(rewards).all() and (rewards >= 0).all()
        _, truth = ground_truth(team.world, paper, team.agents.aim.reshape(1, -1))
        assert np.isfinite(truth).all() and (truth >= 0).all()


def test_uav_moves_at_most_move_step_per_cycle(paper):
    world = World(paper.world, paper.model.move_step, [make_rng(1, "world")])
    start = world.state.uav_pos.copy()
    world.move(start + 5.0)
    assert (np.hypot(*(world.state.uav_pos - start).transpose(2, 0, 1)) <= paper.model.move_step + 1e-12).all()


def test_target_flees_from_a_close_uav(paper):
    world = World(paper.world, paper.model.move_step, [make_rng(1, "world")])
    s = world.state
    s.uav_pos[0] = [[1.0, 1.0], [0.1, 0.1], [1.9, 0.1]]
    s.target_pos[0, 0] = [1.1, 1.0]                      # 0.1 east of UAV 1, inside the flee distance
    world.move(s.uav_pos.copy())
    moved = s.target_pos[0, 0] - [1.1, 1.0]
    expected = paper.world.flee_speed_per_s * paper.world.step_s
    assert moved[0] > 0.99 * expected and abs(moved[1]) < 1e-9


def test_observation_carries_exactly_the_world(paper, labels):
    team = RunBatch(paper, labels, [5, 6], [0.0, 0.0])
    obs = observe(team.world, MOVE)
    assert obs.size == 6 and obs.phase == MOVE
    assert np.array_equal(obs.own_pos[4], team.world.state.uav_pos[1, 1])
    assert obs.uav_seen[4].tolist() == [True, False, True]
    assert observe(team.world, ALIGN).phase == ALIGN


def test_agent_reward_equals_ground_truth(paper, labels):
    team = RunBatch(paper, labels, [11, 12], [0.5, 0.5])
    for _ in range(120):
        rewards = team.cycle()
        assert np.array_equal(rewards, team.truth_reward)
