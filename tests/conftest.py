"""Shared fixtures: the paper scenario and its calibrated labels."""

import pytest

from agent.labels import load_labels
from common.config import load_scenario


@pytest.fixture(scope="session")
def paper():
    return load_scenario("paper")


@pytest.fixture(scope="session")
def labels(paper):
    return load_labels(paper)
