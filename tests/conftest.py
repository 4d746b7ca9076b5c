"""The lanes, by folder: each test is marked with its folder's lane (unit, inprocess, processes), so a lane is chosen
with `-m` and never by marking tests by hand. Shared fixtures: the paper scenario and its calibrated labels; Ctrl-C
restored for the processes tests start."""

import signal
from pathlib import Path

import pytest

from agent.labels import load_labels
from common.config import load_scenario


@pytest.fixture(scope="session")
def paper():
    return load_scenario("paper")


@pytest.fixture(scope="session")
def labels(paper):
    return load_labels(paper)


LANES = ("unit", "inprocess", "processes")
HERE = Path(__file__).resolve().parent


def pytest_collection_modifyitems(config, items):
    for item in items:
        lane = Path(item.fspath).resolve().relative_to(HERE).parts[0]
        if lane not in LANES:
            raise pytest.UsageError(f"{item.nodeid}: a test lives in one of tests/{{{','.join(LANES)}}}/")
        item.add_marker(getattr(pytest.mark, lane))


def pytest_configure(config):
    """A suite started in the background without job control (`pytest &` in a script) inherits SIGINT ignored, and
    so would every process it starts: a test that sends one SIGINT would see it ignored (a sweep then ran to its end
    and exited 0). Processes started from here get SIGINT's default back (a handled signal is reset at exec)."""
    if signal.getsignal(signal.SIGINT) == signal.SIG_IGN:
        signal.signal(signal.SIGINT, signal.default_int_handler)
