"""Whole-run determinism: same seed twice gives the same run at every cycle, different seeds differ,
and runs batched side by side equal the same runs computed alone (one model, any batch shape)."""

import numpy as np

from agent.labels import load_labels
from agent.policy import PolicyPair
from common.config import load_scenario
from common.observation import ALIGN, MOVE, single, slot_counts
from common.rng import make_rng
from prl.experiments.runner import History, RunBatch, peer_counts, train_and_test
from world.sensors import listings, observe

FIELDS = ("reward", "q_motion", "q_sensor", "td_motion", "td_sensor", "epsilon")



def received(fields: dict) -> dict:
    """A world listing (plain values, as the Sensors message carries it) as the arrays its decoder gives."""
    return {"episode": fields["episode"], "own_pos": np.array(fields["own_pos"]),
            "uav_ids": np.array(fields["uav_ids"], dtype=np.int64),
            "uav_pos": np.array(fields["uav_pos"], dtype=float).reshape(-1, 2),
            "target_ids": np.array(fields["target_ids"], dtype=np.int64),
            "target_pos": np.array(fields["target_pos"], dtype=float).reshape(-1, 2),
            "target_values": np.array(fields["target_values"], dtype=float)}


def announced_counts(target_ids: np.ndarray, beacons: list[np.ndarray], n_targets: int) -> np.ndarray:
    """A lone agent's peer counts per slot: how many heard beacons' tracked lists hold each slot's target."""
    announced = np.zeros(n_targets, dtype=np.int64)
    for tracked in beacons:
        announced[tracked] += 1
    return slot_counts(target_ids, announced[None])

def run(paper, labels, seeds, lams, steps=160):
    """Every cycle's metrics and every cycle's positions of a team."""
    team = RunBatch(paper, labels, seeds, lams)
    history = History.empty(steps, len(seeds), paper.world.n_uavs)
    positions = []
    for t in range(steps):
        history.reward[t] = team.cycle()
        a, shape = team.agents, history.reward.shape[1:]
        history.q_motion[t], history.q_sensor[t] = a.motion.q.reshape(*shape, 4), a.sensor.q.reshape(*shape, 4)
        history.td_motion[t], history.td_sensor[t] = a.motion.last_delta.reshape(shape), a.sensor.last_delta.reshape(shape)
        history.epsilon[t] = a.epsilon.reshape(shape)
        positions.append((team.world.state.uav_pos.copy(), team.world.state.target_pos.copy()))
    return history, positions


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


def test_each_uav_alone_equals_the_batched_team_with_a_finite_sensing_range():
    """The agent node's path (one UAV, the world's listing of it, its peers' beacons) equals the batched team, bit for bit,
    when rows are padded to the widest UAV and some UAVs sense nothing at all."""
    s = load_scenario("team10").replace(**{"world.sensing_range": 0.9, "world.camera_range": 0.7})
    labels, n, lam = load_labels(s), s.world.n_uavs, 0.5
    team = RunBatch(s, labels, [5], [lam])
    alone = [PolicyPair(s, labels, np.array([lam]), [make_rng(5, "agent", k)]) for k in range(1, n + 1)]
    world, empty_rows, padded_rows = team.world, 0, 0
    for _ in range(150):
        world.begin_cycle()
        obs = observe(world, MOVE)
        destinations = team.agents.decide_move(obs)
        for k, pair in enumerate(alone):
            assert np.array_equal(pair.decide_move(single(MOVE, obs.step, **received(listings(obs)[k])))[0], destinations[k])
        world.move(destinations.reshape(1, n, 2))
        obs = observe(world, ALIGN)
        aims = team.agents.decide_align(obs)
        empty_rows += int((~obs.target_seen).all(axis=1).sum())
        padded_rows += int((~obs.target_seen).any(axis=1).sum())
        for k, pair in enumerate(alone):
            assert pair.decide_align(single(ALIGN, obs.step, **received(listings(obs)[k])))[0] == aims[k]
        rewards = team.agents.end_cycle(peer_counts(team.agents, s, 1, n, world.state.uav_pos))
        beacons = [p.target_ids[0, p.tracked[0]] for p in alone]
        for k, pair in enumerate(alone):
            heard = [b for j, b in enumerate(beacons) if j != k]
            assert pair.end_cycle(announced_counts(pair.target_ids, heard, s.world.n_targets))[0] == rewards[k]
    for k, pair in enumerate(alone):
        assert np.array_equal(pair.motion.q[0], team.agents.motion.q[k])
        assert np.array_equal(pair.sensor.q[0], team.agents.sensor.q[k])
    assert empty_rows > 0 and padded_rows > empty_rows
    assert team.agents.sensor.q.any() and team.agents.motion.q.any()
