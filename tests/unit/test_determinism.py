"""Whole-run determinism: same seed twice gives the same run at every cycle, different seeds differ,
and runs batched side by side equal the same runs computed alone (one model, any batch shape)."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from agent.fuzzy_pair import PolicyPair
from agent.labels import load_labels
from common.config import load_scenario
from common.observation import ALIGN, EMPTY, MOVE, sensed, single, slot_counts
from common.rng import make_rng
from prl.experiments.runner import History, RunBatch, peer_counts, train_and_test
from world.sensors import LISTED, listings, observe

FIELDS = ("reward", "q_motion", "q_sensor", "td_motion", "td_sensor", "epsilon")



def received(row: tuple | dict) -> dict:
    """A world listing (plain values, as the Sensors message carries it) as the arrays its decoder gives."""
    fields = row if isinstance(row, dict) else dict(zip(LISTED, row))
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
            assert np.array_equal(pair.decide_move(single(MOVE, obs.step, **received(listings(world)[k])))[0], destinations[k])
        world.move(destinations.reshape(1, n, 2))
        obs = observe(world, ALIGN)
        aims = team.agents.decide_align(obs)
        empty_rows += int((~obs.target_seen).all(axis=1).sum())
        padded_rows += int((~obs.target_seen).any(axis=1).sum())
        for k, pair in enumerate(alone):
            assert pair.decide_align(single(ALIGN, obs.step, **received(listings(world)[k])))[0] == aims[k]
        rewards = team.agents.end_cycle(*peer_counts(team.agents, s, 1, n, world.state.uav_pos))
        beacons = [p.target_ids[0, p.tracked[0]] for p in alone]
        for k, pair in enumerate(alone):
            heard = [b for j, b in enumerate(beacons) if j != k]
            assert pair.end_cycle(announced_counts(pair.target_ids, heard, s.world.n_targets))[0] == rewards[k]
    for k, pair in enumerate(alone):
        assert np.array_equal(pair.motion.q[0], team.agents.motion.q[k])
        assert np.array_equal(pair.sensor.q[0], team.agents.sensor.q[k])
    assert empty_rows > 0 and padded_rows > empty_rows
    assert team.agents.sensor.q.any() and team.agents.motion.q.any()


def stacked_singles(rows: list) -> list[np.ndarray]:
    """The reference for `sensed`: each row's `single`, padded to the widest with empty slots at 0, stacked."""
    m = max(o.uav_ids.shape[1] for o in rows)
    k = max(o.target_ids.shape[1] for o in rows)

    def pad(a, width, fill):
        extra = width - a.shape[1]
        return a if not extra else np.concatenate([a, np.full((1, extra, *a.shape[2:]), fill, dtype=a.dtype)], axis=1)
    return [np.concatenate([o.episode for o in rows]), np.concatenate([o.own_pos for o in rows]),
            np.concatenate([pad(o.uav_ids, m, EMPTY) for o in rows]), np.concatenate([pad(o.uav_pos, m, 0.0) for o in rows]),
            np.concatenate([pad(o.target_ids, k, EMPTY) for o in rows]),
            np.concatenate([pad(o.target_pos, k, 0.0) for o in rows]),
            np.concatenate([pad(o.target_values, k, 0.0) for o in rows])]


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 4), st.integers(0, 3)), min_size=1, max_size=6), st.integers(0, 2**31))
def test_a_batch_of_sensed_lists_is_its_rows_singles_stacked_bit_for_bit(shape, seed):
    rng = np.random.default_rng(seed)
    rows = [received({"episode": int(rng.integers(3)), "own_pos": rng.random(2).tolist(),
                      "uav_ids": sorted(rng.choice(20, p, replace=False).tolist()), "uav_pos": rng.random((p, 2)).tolist(),
                      "target_ids": sorted(rng.choice(9, t, replace=False).tolist()),
                      "target_pos": rng.random((t, 2)).tolist(), "target_values": rng.random(t).tolist()})
            for p, t in shape]
    expected = stacked_singles([single(MOVE, 4, **r) for r in rows])
    for as_given in (lambda a: a, lambda a: a.tolist()):            # arrays, and the lists a decoded struct holds
        batch = sensed(MOVE, 4, np.array([r["episode"] for r in rows]), np.array([r["own_pos"] for r in rows]),
                       *([as_given(r[f]) for r in rows]
                         for f in ("uav_ids", "uav_pos", "target_ids", "target_pos", "target_values")))
        assert_observation_equals(batch, expected)


def assert_observation_equals(obs, expected: list[np.ndarray]) -> None:
    got = [obs.episode, obs.own_pos, obs.uav_ids, obs.uav_pos, obs.target_ids, obs.target_pos, obs.target_values]
    for name, e, g in zip(("episode", "own_pos", "uav_ids", "uav_pos", "target_ids", "target_pos", "target_values"),
                          expected, got):
        assert g.dtype == e.dtype and g.shape == e.shape and np.array_equal(g, e), name


def test_a_host_reads_its_sensor_structs_as_the_singles_of_their_listings_without_the_uav_itself():
    """A host takes sensor messages as the codec's structs (lists): alone or batched, each row is the `single` of
    its message, a listing of the UAV itself (which the world never sends) left out."""
    from agent.brain import observations
    from common.messages import Limits, Sensors

    paper = load_scenario()
    listings = [{"episode": 0, "own_pos": [1.0, 2.0], "uav_ids": [1, 2], "uav_pos": [[0.5, 0.5], [1.8, 1.0]],
                 "target_ids": [0, 4], "target_pos": [[1.5, 1.5], [2.0, 0.5]], "target_values": [3.0, 1.0]},
                {"episode": 0, "own_pos": [0.5, 0.5], "uav_ids": [0, 1, 2], "uav_pos": [[1.0, 2.0], [0.5, 0.5], [1.8, 1.0]],
                 "target_ids": [], "target_pos": [], "target_values": []},                      # lists UAV 2 itself
                {"episode": 0, "own_pos": [1.8, 1.0], "uav_ids": [], "uav_pos": [], "target_ids": [5],
                 "target_pos": [[1.9, 1.0]], "target_values": [1.0]}]
    structs = [Sensors.wire(Sensors.encode_row(("r", "world", 3, 0, 3.6, 0.0), [MOVE, "train", *f.values(), []]),
                            Limits.of(paper)) for f in listings]
    singles = []
    for k, f in enumerate(listings, 1):
        r = received(f)
        keep = r["uav_ids"] != k - 1
        singles.append(single(MOVE, 3, **{**r, "uav_ids": r["uav_ids"][keep], "uav_pos": r["uav_pos"][keep]}))
    assert_observation_equals(observations(structs, MOVE, [1, 2, 3]), stacked_singles(singles))
    for k in (1, 2, 3):
        assert_observation_equals(observations([structs[k - 1]], MOVE, [k]), stacked_singles([singles[k - 1]]))


def test_the_worlds_listing_rows_are_the_sensors_fields_in_their_declared_order():
    """The world sends a listing as a row (`Node.prepare_row`): phase, mode, the listing, then absent."""
    from common.messages import Sensors
    assert tuple(Sensors.own_specs()) == ("phase", "mode", *LISTED, "absent")


@pytest.mark.parametrize("name,overrides", [("paper", {}), ("team10", {"world.sensing_range": 0.9, "world.camera_range": 0.7}),
                                            ("team300", {}), ("team1000", {})])
def test_the_worlds_listings_are_its_observation_of_every_uav(name, overrides):
    """`listings` (the world's sensor messages, from the neighbour query's lists) carries exactly what `observe`
    (the in-process model's padded arrays) holds in each UAV's filled slots, in the same order, the same floats:
    unlimited sensing (paper), brute force (team10) and the k-d tree (team300, team1000), over several cycles."""
    s = load_scenario(name, overrides)
    world = RunBatch(s, load_labels(s), [4], [0.0]).world
    for _ in range(3):
        world.begin_cycle()
        obs = observe(world, MOVE)
        peers, targets = obs.uav_seen, obs.target_seen
        for k, row in enumerate(listings(world)):
            assert row == (int(obs.episode[k]), obs.own_pos[k].tolist(), obs.uav_ids[k][peers[k]].tolist(),
                           obs.uav_pos[k][peers[k]].tolist(), obs.target_ids[k][targets[k]].tolist(),
                           obs.target_pos[k][targets[k]].tolist(), obs.target_values[k][targets[k]].tolist()), k
        world.move(world.state.uav_pos + 0.05, np.ones((1, s.world.n_uavs), dtype=bool))
