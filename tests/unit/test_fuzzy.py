"""The rule base: memberships, normalised firing strengths and corner cases."""

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from agent.fuzzy import Labels, firing_strengths, high_membership, rule_output

LABELS = Labels(a=(1.0, 0.5), b=(10.0, 5.0))


@given(st.floats(0, 1e6), st.floats(0, 1e6))
def test_firing_strengths_sum_to_one(x1, x2):
    phi = firing_strengths(np.array(x1), np.array(x2), LABELS)
    assert phi.min() >= 0.0
    assert abs(phi.sum() - 1.0) < 1e-12


def test_corners_reproduce_their_rule():
    q = np.array([1.0, 2.0, 3.0, 4.0])
    corners = {(0.0, 0.0): 1.0, (0.0, 100.0): 2.0, (100.0, 0.0): 3.0, (100.0, 100.0): 4.0}
    for (x1, x2), expected in corners.items():
        phi = firing_strengths(np.array(x1), np.array(x2), LABELS)
        assert rule_output(phi, q) == expected


def test_membership_is_log_scale_shoulder():
    a, b = 1.0, 10.0
    mid = np.expm1((np.log1p(a) + np.log1p(b)) / 2)
    assert abs(high_membership(np.array(mid), a, b) - 0.5) < 1e-12
    assert high_membership(np.array([0.5, 20.0]), a, b).tolist() == [0.0, 1.0]


def test_labels_reject_bad_breakpoints():
    import pytest
    with pytest.raises(ValueError):
        Labels(a=(2.0, 0.0), b=(1.0, 1.0))
