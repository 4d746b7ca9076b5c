"""Whole-run determinism: same seed twice gives the same run at every cycle, different seeds differ,
and runs batched side by side equal the same runs computed alone (one model, any batch shape)."""

import numpy as np

from prl.runner import Team, Trace, train_and_test

FIELDS = ("reward", "q_motion", "q_sensor", "td_motion", "td_sensor", "epsilon")


def run(paper, labels, seeds, lams, steps=160):
    """Every cycle's metrics and every cycle's positions of a team."""
    team = Team(paper, labels, seeds, lams)
    trace = Trace.empty(steps, len(seeds), paper.world.n_uavs)
    positions = []
    for t in range(steps):
        trace.reward[t] = team.cycle()
        a, shape = team.agents, trace.reward.shape[1:]
        trace.q_motion[t], trace.q_sensor[t] = a.motion.q.reshape(*shape, 4), a.sensor.q.reshape(*shape, 4)
        trace.td_motion[t], trace.td_sensor[t] = a.motion.last_delta.reshape(shape), a.sensor.last_delta.reshape(shape)
        trace.epsilon[t] = a.epsilon.reshape(shape)
        positions.append((team.world.state.uav_pos.copy(), team.world.state.target_pos.copy()))
    return trace, positions


def test_same_seed_same_run_every_cycle(paper, labels):
    a, pos_a = run(paper, labels, [7], [0.5])
    b, pos_b = run(paper, labels, [7], [0.5])
    for name in FIELDS:
        assert np.array_equal(getattr(a, name), getattr(b, name)), name
    for (ua, ta), (ub, tb) in zip(pos_a, pos_b):
        assert np.array_equal(ua, ub) and np.array_equal(ta, tb)


def test_different_seeds_differ(paper, labels):
    a, _ = run(paper, labels, [7], [0.5])
    b, _ = run(paper, labels, [8], [0.5])
    assert not np.array_equal(a.reward, b.reward)
    assert not np.array_equal(a.q_motion[-1], b.q_motion[-1])


def test_batched_runs_equal_single_runs(paper, labels):
    batched, pos = run(paper, labels, [3, 4, 5], [0.0, 0.5, 0.9])
    for i, (seed, lam) in enumerate(zip([3, 4, 5], [0.0, 0.5, 0.9])):
        single, pos_single = run(paper, labels, [seed], [lam])
        for name in FIELDS:
            assert np.array_equal(getattr(batched, name)[:, i], getattr(single, name)[:, 0]), name
        assert all(np.array_equal(u[i], us[0]) for (u, _), (us, _) in zip(pos, pos_single))


def test_test_phase_is_deterministic_and_greedy(paper, labels):
    a = train_and_test(paper, labels, [1], [0.0], 100, 60)
    b = train_and_test(paper, labels, [1], [0.0], 100, 60)
    assert np.array_equal(a.test_reward, b.test_reward)
    assert np.array_equal(a.q_motion, b.q_motion)
