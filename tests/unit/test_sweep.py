"""`prl sweep`'s grids: parsing, and a bad value or field refused naming the cell and the field."""

from __future__ import annotations

import subprocess

import pytest

from common.config import load_scenario
from common.errors import ScenarioError
from prl.experiments import sweep, workers
from prl.runtime.launch import prl_command

TINY = {"run.train_steps": 60, "run.test_steps": 30}
CLI = prl_command()


@pytest.fixture
def cluster():
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                                  scheduler_port=0, dashboard_address="127.0.0.1:0") as local:
        yield local


def test_grids_parse_and_a_bad_value_or_field_is_refused_naming_cell_and_field():
    grid = sweep.parse_grid(["flee_distance=0.2,0.3", "learning.traces=replacing,accumulating"])
    assert grid == [("world.flee_distance", [0.2, 0.3]), ("learning.traces", ["replacing", "accumulating"])]
    assert len(sweep.plan_cells(load_scenario("paper"), grid)) == 4
    with pytest.raises(ScenarioError, match=r"cell world.flee_distance=-1: .*world.flee_distance"):
        sweep.plan_cells(load_scenario("paper"), sweep.parse_grid(["world.flee_distance=0.2,-1"]))
    with pytest.raises(ScenarioError, match="no_such"):
        sweep.parse_grid(["world.no_such=1,2"])
    with pytest.raises(ScenarioError, match="twice"):
        sweep.parse_grid(["world.flee_distance=1", "flee_distance=2"])
    bad = subprocess.run([*CLI, "sweep", "--grid", "learning.traces=replacing,bogus", "--out", "/nonexistent/x"],
                         capture_output=True, text=True, timeout=120)
    assert bad.returncode == 2 and "cell learning.traces=bogus" in bad.stderr and "learning.traces" in bad.stderr
    with pytest.raises(ScenarioError, match="expected tcp://HOST:PORT"):
        workers.DaskBackend("foo")
