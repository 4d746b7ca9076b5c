"""M_n: a target tracked by several UAVs shares its value among them, through the peers' beacons."""

import numpy as np
import pytest

from agent.fuzzy_pair import PolicyPair
from common.observation import ALIGN, Observation
from common.rng import make_rng


def two_uavs_one_target(paper):
    s = paper.replace(**{"world.n_uavs": 2, "world.target_values": [3.0]})
    uav_pos = np.array([[0.5, 1.0], [1.5, 1.0]])
    obs = Observation(phase=ALIGN, step=0, episode=np.zeros(2, dtype=np.int64), own_pos=uav_pos.copy(),
                      uav_ids=np.array([[1], [0]]), uav_pos=uav_pos[[[1], [0]]],
                      target_ids=np.array([[0], [0]]), target_pos=np.array([[[1.0, 1.0]]] * 2),
                      target_values=np.array([[3.0]] * 2))
    return s, obs


def test_shared_target_halves_each_reward(paper, labels):
    s, obs = two_uavs_one_target(paper)
    pair = PolicyPair(s, labels, np.zeros(2), [make_rng(0, "agent", k) for k in (1, 2)])
    pair.decide_align(obs)
    assert pair.tracked.tolist() == [[True], [True]]
    shared = pair.receive_reward(np.array([[1], [1]]))            # each hears the other's beacon
    assert shared == pytest.approx([3.0 / (2 * 0.5)] * 2)         # V / (M d), M = 2, d = 0.5
    alone = pair.receive_reward(np.array([[0], [0]]))              # no beacon heard
    assert alone == pytest.approx([3.0 / 0.5] * 2)


def test_lost_beacons_only_change_what_agents_believe(paper, labels):
    """Without beacons every UAV thinks it tracks alone: its own reward is at least the true one."""
    from prl.experiments.runner import RunBatch
    lossy = RunBatch(paper.replace(**{"link.beacon_loss": 1.0}), labels, [9], [0.0])
    clean = RunBatch(paper, labels, [9], [0.0])
    inflated = 0
    for _ in range(60):
        believed, truth = lossy.cycle(), lossy.truth_reward
        assert (believed >= truth - 1e-12).all()
        inflated += int((believed > truth + 1e-12).any())
        assert np.array_equal(clean.cycle(), clean.truth_reward)
    assert inflated > 0
