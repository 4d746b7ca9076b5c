"""Hand-computed potentials, field-of-view edges, distance floor and reward."""

import math

import numpy as np
import pytest

from common.geometry import candidate_points, fov_sets, potential, reward

HALF = math.radians(30)


def at_bearing(deg, r=1.0, origin=(0.0, 0.0)):
    return [origin[0] + r * math.cos(math.radians(deg)), origin[1] + r * math.sin(math.radians(deg))]


def test_potential_hand_computed():
    point = np.array([[0.0, 0.0]])
    sources = np.array([[1.0, 0.0], [0.0, 2.0]])
    charges = np.array([3.0, 1.0])
    # 3 / 1^2 + 1 / 2^2
    assert potential(point, sources, charges, d_floor=0.05)[0] == pytest.approx(3.25)


def test_potential_distance_floor():
    point = np.array([[0.0, 0.0]])
    sources = np.array([[0.01, 0.0], [0.0, 0.0]])
    charges = np.array([3.0, 1.0])
    # both closer than the floor 0.1: (3 + 1) / 0.1^2
    assert potential(point, sources, charges, d_floor=0.1)[0] == pytest.approx(400.0)


def test_potential_zero_charge_leaves_source_out():
    point = np.array([[0.0, 0.0]])
    sources = np.array([[1.0, 0.0], [0.0, 0.0]])
    assert potential(point, sources, np.array([1.0, 0.0]), 0.05)[0] == pytest.approx(1.0)


@pytest.mark.parametrize("deg,inside", [(30.0, True), (-30.0, True), (29.9, True), (30.1, False), (-30.1, False),
                                        (180.0, False), (90.0, False), (0.0, True)])
def test_camera_cone_edges(deg, inside):
    origin = np.array([0.5, 0.5])
    aims = np.array([at_bearing(0.0, 1.0, (0.5, 0.5))])
    points = np.array([at_bearing(deg, 0.7, (0.5, 0.5))])
    assert bool(fov_sets(origin, aims, points, HALF, math.inf)[0, 0]) is inside


def test_camera_cone_edges_in_any_direction():
    origin = np.array([1.0, 1.0])
    for aim_deg in range(0, 360, 15):
        aims = np.array([at_bearing(aim_deg, 0.5, (1.0, 1.0))])
        pts = np.array([at_bearing(aim_deg + 30, 0.3, (1.0, 1.0)), at_bearing(aim_deg - 30, 0.9, (1.0, 1.0)),
                        at_bearing(aim_deg + 31, 0.3, (1.0, 1.0)), at_bearing(aim_deg + 180, 0.3, (1.0, 1.0))])
        assert fov_sets(origin, aims, pts, HALF, math.inf)[0].tolist() == [True, True, False, False]


def test_aimed_target_always_seen_and_range_limits():
    origin = np.array([0.0, 0.0])
    targets = np.array([[1.0, 0.0], [3.0, 0.1], [0.0, 0.0]])
    views = fov_sets(origin, targets, targets, HALF, max_range=2.0)
    assert views[0].tolist() == [True, False, True]     # far one out of range, one under the UAV seen
    assert views[2].tolist() == [False, False, True]    # aiming at the point below sees only it


def test_reward_shared_targets_and_floor():
    tracked = np.array([True, True, False])
    dist = np.array([0.5, 0.01, 1.0])
    values = np.array([3.0, 1.0, 3.0])
    multiplicity = np.array([2, 1, 0])
    # 3 / (2 * 0.5) + 1 / (1 * 0.05)
    assert reward(tracked, dist, values, multiplicity, d_floor=0.05, exponent=1.0) == pytest.approx(3.0 + 20.0)
    assert reward(tracked, dist, values, multiplicity, d_floor=0.05, exponent=2.0) == pytest.approx(6.0 + 400.0)


def test_candidates_on_circle_and_clamped():
    c = candidate_points(np.array([1.0, 1.0]), 0.1, 2.0)
    assert np.allclose(np.hypot(*(c - 1.0).T), 0.1)
    corner = candidate_points(np.array([0.0, 2.0]), 0.1, 2.0)
    assert corner.min() >= 0.0 and corner.max() <= 2.0


@pytest.mark.parametrize("centres,points", [(5, 7), (400, 900)])   # brute force, then the k-d tree
def test_within_lists_exactly_the_points_in_range(centres, points):
    from common.neighbours import within
    rng = np.random.default_rng(centres)
    c, p = rng.uniform(0, 10, (centres, 2)), rng.uniform(0, 10, (points, 2))
    ids = within(c[None], p[None], 1.3)
    d = np.hypot(c[:, None, 0] - p[None, :, 0], c[:, None, 1] - p[None, :, 1])
    for row, expected in zip(ids, d <= 1.3):
        assert row[row >= 0].tolist() == np.nonzero(expected)[0].tolist()
        assert (row[(row >= 0).sum():] == -1).all()            # filled slots first, ascending, then padding
    assert within(c[None], p[None], math.inf).tolist() == [list(range(points))] * centres
    twice = within(np.stack([c, c[::-1]]), np.stack([p, p]), 1.3)                 # runs side by side
    assert np.array_equal(twice[:centres], ids) and np.array_equal(twice[centres:][::-1][:, :ids.shape[1]], ids)


def test_within_pads_an_empty_neighbourhood_to_one_empty_slot():
    from common.neighbours import within
    assert within(np.zeros((1, 2, 2)), np.full((1, 3, 2), 5.0), 1.0).tolist() == [[-1], [-1]]


@pytest.mark.parametrize("size", [10, 800])   # brute force, then the k-d tree
def test_nearest_is_the_closest_source(size):
    from common.neighbours import nearest
    rng = np.random.default_rng(size)
    pts, src = rng.uniform(0, 5, (2, size * 2, 2)), rng.uniform(0, 5, (2, size, 2))
    d2 = ((pts[:, :, None, :] - src[:, None, :, :]) ** 2).sum(-1)
    assert np.array_equal(nearest(pts, src), d2.argmin(-1))
