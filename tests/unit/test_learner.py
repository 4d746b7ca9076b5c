"""TD(lambda) updates computed by hand, lambda = 0 as one-step Q-learning, trace resets, selection."""

import numpy as np
import pytest

from agent.fuzzy_pair import select
from agent.learner import TDLambda
from common.observation import ALIGN, MOVE
from prl.experiments.runner import RunBatch
from world.sensors import observe


def learner_with(q, phi, trace):
    learner = TDLambda(1)
    learner.q = np.array([q], dtype=float)
    learner.trace = np.array([trace], dtype=float)
    learner.remember(np.array([phi], dtype=float), np.array([0]))
    return learner


def test_one_td_lambda_update_by_hand():
    learner = learner_with([1, 2, 3, 4], [0.5, 0.5, 0, 0], [0.2, 0, 0, 0.1])
    delta = learner.update(np.array([1.0]), np.array([5.0]), alpha=0.5, gamma=0.9, lam=np.array([0.5]))
    # Q(s,a) = 1.5; delta = 1 + 0.9*5 - 1.5 = 4; e = 0.45*[.2,0,0,.1] + [.5,.5,0,0]; q += 0.5*4*e
    assert delta[0] == pytest.approx(4.0)
    assert learner.trace[0] == pytest.approx([0.59, 0.5, 0.0, 0.045])
    assert learner.q[0] == pytest.approx([2.18, 3.0, 3.0, 4.09])


def test_lambda_zero_is_one_step_q_learning():
    q, phi = np.array([0.3, -1.0, 2.0, 0.5]), np.array([0.1, 0.2, 0.3, 0.4])
    learner = learner_with(q, phi, [7.0, 7.0, 7.0, 7.0])   # old traces must not matter
    r, next_max, alpha, gamma = 2.0, 1.5, 0.75, 0.9
    learner.update(np.array([r]), np.array([next_max]), alpha, gamma, np.array([0.0]))
    delta = r + gamma * next_max - phi @ q
    assert learner.q[0] == pytest.approx(q + alpha * delta * phi)


def test_no_update_without_a_pending_decision():
    learner = TDLambda(1)
    learner.update(np.array([5.0]), np.array([1.0]), 0.75, 0.9, np.array([0.9]))
    assert not learner.q.any() and not learner.trace.any()


def test_traces_reset_at_rerandomisation(paper, labels):
    team = RunBatch(paper, labels, [3], [0.9])
    period = paper.world.rerandomize_cycles
    for _ in range(period):
        team.cycle()
    assert team.agents.motion.trace.any() and team.agents.sensor.trace.any()
    assert team.world.begin_cycle()                                   # the world re-places everything
    destinations = team.agents.decide_move(observe(team.world, MOVE))
    assert not team.agents.motion.trace.any()
    q_before = team.agents.sensor.q.copy()
    team.world.move(destinations.reshape(1, -1, 2))
    team.agents.decide_align(observe(team.world, ALIGN))
    assert not team.agents.sensor.trace.any()
    assert not np.array_equal(q_before, team.agents.sensor.q)        # the pending update still happened


def test_select_breaks_ties_uniformly_and_explores():
    values = np.array([[1.0, 3.0, 3.0, 0.0, 3.0]] * 3000)
    u = np.random.default_rng(0).random((3000, 3))
    valid = np.ones(values.shape, dtype=bool)
    greedy = select(values, valid, np.zeros(3000), u)
    counts = np.bincount(greedy, minlength=5)
    assert counts[[0, 3]].sum() == 0
    assert all(900 < c < 1100 for c in counts[[1, 2, 4]])
    explored = select(values, valid, np.ones(3000), u)
    assert all(c > 450 for c in np.bincount(explored, minlength=5))


def test_select_never_picks_an_empty_slot():
    values = np.array([[9.0, 3.0, 3.0, 0.0, 9.0]] * 3000)
    valid = np.array([[False, True, True, True, False]] * 3000)
    u = np.random.default_rng(1).random((3000, 3))
    greedy = np.bincount(select(values, valid, np.zeros(3000), u), minlength=5)
    assert greedy[[0, 3, 4]].sum() == 0 and all(1300 < c < 1700 for c in greedy[[1, 2]])
    explored = np.bincount(select(values, valid, np.ones(3000), u), minlength=5)
    assert explored[[0, 4]].sum() == 0 and all(850 < c < 1150 for c in explored[1:4])
    none_valid = select(values, np.zeros_like(valid), np.full(3000, 0.5), u)
    assert (none_valid == 0).all()


def test_the_extended_sensor_rule_base_reads_the_peers_announcements_as_s2():
    """paper-peers (model.sensor_peers = "announced"): every s2 the sensor rule base scores is a count of peers
    announcing the target in their last beacons, 0..N-1, and peers do announce (some are not 0); the paper's s2 is
    a potential instead."""
    from agent.labels import load_labels
    from common.config import load_scenario
    from prl.experiments.runner import RunBatch

    seen: dict[str, list[np.ndarray]] = {"paper-peers": [], "paper-tuned": []}
    for name in seen:
        scenario = load_scenario(name)
        team = RunBatch(scenario, load_labels(scenario), [1, 2], [0.0, 0.0])
        team.agents.on_features = lambda policy, x1, x2, name=name: policy == "sensor" and seen[name].append(x2)
        for _ in range(60):
            team.cycle()
    counts = np.concatenate(seen["paper-peers"])
    assert set(np.unique(counts)) <= {0.0, 1.0, 2.0} and (counts > 0).mean() > 0.2
    assert not set(np.unique(np.concatenate(seen["paper-tuned"]))) <= {0.0, 1.0, 2.0}
