"""`prl sweep`: grid parsing and its errors, bit-for-bit equality across backends and worker counts, resume,
an interrupted sweep, a SIGKILLed Dask worker, refusal of a changed scenario in the same folder, outputs.

Every Dask cluster here is a LocalCluster bound to 127.0.0.1 on free ports, started and closed by its test."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import threading
import time

import pytest

from common.config import load_scenario
from common.errors import ScenarioError
from prl.experiments import sweep, workers
from prl.runtime.launch import prl_command

TINY = {"run.train_steps": 60, "run.test_steps": 30}
CLI = prl_command()


def tiny_sweep(values=(0.2, 0.3), runs=4, batch=2):
    base = load_scenario("paper", TINY)
    grid = sweep.parse_grid([f"world.flee_distance={','.join(map(str, values))}"])
    return sweep.plan_cells(base, grid), sweep.SweepSpec(grid, [0.0, 0.9], runs, batch)


def results(records):
    return [(r["values"], r["results"]) for r in records]


def local_cluster():
    distributed = pytest.importorskip("distributed")
    return distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                                    scheduler_port=0, dashboard_address="127.0.0.1:0")


@pytest.fixture(scope="module")
def cluster():
    """One cluster for the tests that only use it (they run on one xdist worker, `xdist_group("dask")`)."""
    with local_cluster() as local:
        yield local


@pytest.fixture
def own_cluster():
    """A cluster of the test's own, for a test that kills one of its workers."""
    with local_cluster() as local:
        yield local


@pytest.mark.xdist_group("dask")
def test_results_are_bit_for_bit_the_same_locally_with_any_worker_count_and_batch_and_on_dask(tmp_path, cluster):
    cells, spec = tiny_sweep()
    one = sweep.run_sweep(cells, spec, tmp_path / "one", workers.LocalBackend(1), say=lambda _: None)
    cells, other = tiny_sweep(batch=3)
    two = sweep.run_sweep(cells, other, tmp_path / "two", workers.LocalBackend(2), say=lambda _: None)
    on_dask = sweep.run_sweep(cells, spec, tmp_path / "dask", workers.DaskBackend(cluster.scheduler_address),
                              say=lambda _: None)
    assert results(one) == results(two) == results(on_dask)
    assert len(one[0]["results"]["before"]) == 4 and set(one[0]["results"]) == {"before", "0", "0.9"}


def test_a_rerun_skips_finished_cells_and_a_changed_scenario_in_the_same_folder_is_refused(tmp_path):
    cells, spec = tiny_sweep()
    said = []
    first = sweep.run_sweep(cells, spec, tmp_path, workers.LocalBackend(2), say=said.append)
    stamps = {p.name: p.stat().st_mtime_ns for p in (tmp_path / "cells").iterdir()}
    cells, spec = tiny_sweep(values=(0.2, 0.3, 0.4))
    again = sweep.run_sweep(cells, spec, tmp_path, workers.LocalBackend(2), say=said.append)
    assert "2 of 3 cells already done" in said[2] and results(again)[:2] == results(first)
    assert all((tmp_path / "cells" / name).stat().st_mtime_ns == t for name, t in stamps.items())
    changed = subprocess.run([*CLI, "sweep", "--grid", "world.flee_distance=0.2", "--runs", "4", "--lambda", "0,0.9",
                              "--set", "run.train_steps=61", "--set", "run.test_steps=30", "--out", str(tmp_path)],
                             capture_output=True, text=True, timeout=120)
    assert changed.returncode == 2, changed.stderr
    assert "cell world.flee_distance=0.2" in changed.stderr and "run.train_steps 61 here, 60" in changed.stderr


def test_an_interrupted_sweep_keeps_its_finished_cells_and_the_rerun_completes_without_recomputing(tmp_path):
    args = [*CLI, "sweep", "--grid", "world.flee_distance=0.1,0.2,0.3,0.4,0.5,0.6", "--runs", "4", "--lambda", "0",
            "--set", "run.train_steps=150", "--set", "run.test_steps=30", "--workers", "1", "--out", str(tmp_path)]
    proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    cells = tmp_path / "cells"
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and not (cells.is_dir() and any(cells.glob("*.json"))):
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGINT)
    stopped = time.monotonic()
    _, err = proc.communicate(timeout=60)
    assert time.monotonic() - stopped < 10 and proc.returncode == 130, err
    kept = {p.name: p.read_text() for p in cells.glob("*.json")}
    assert 1 <= len(kept) < 6 and not list(cells.glob("*.tmp"))
    rerun = subprocess.run(args, capture_output=True, text=True, timeout=300)
    assert rerun.returncode == 0, rerun.stderr
    assert f"{len(kept)} of 6 cells already done" in rerun.stderr
    assert all((cells / name).read_text() == text for name, text in kept.items())
    data = json.loads((tmp_path / "sweep.json").read_text())
    assert len(data["cells"]) == 6 and (tmp_path / "sweep.png").stat().st_size > 1000
    assert len((tmp_path / "sweep.csv").read_text().splitlines()) == 1 + 6 * 2


def test_two_grid_fields_make_a_heatmap(tmp_path):
    out = tmp_path / "s"
    run = subprocess.run([*CLI, "sweep", "--grid", "world.flee_distance=0.2,0.3", "--grid", "model.move_step=0.1,0.2",
                          "--runs", "2", "--lambda", "0.5", "--set", "run.train_steps=40", "--set",
                          "run.test_steps=20", "--out", str(out)], capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr
    assert (out / "sweep_heatmap.png").stat().st_size > 1000
    rows = (out / "sweep.csv").read_text().splitlines()
    assert rows[0].startswith("world.flee_distance,model.move_step,policy,mean") and len(rows) == 1 + 4 * 2


@pytest.mark.xdist_group("dask")
def test_table1_on_dask_gives_the_numbers_of_local_workers_and_the_calibration_study_refuses(tmp_path, cluster):
    """Table 1 on the Dask cluster equals local workers' (baselines run the same pool of tasks, so only table1 is
    run both ways)."""
    tiny = ["paper", "--runs", "2", "--steps", "40", "--set", "run.test_steps=20"]
    runs = {}
    for where, flags in (("local", ["--jobs", "2"]), ("dask", ["--scheduler", cluster.scheduler_address])):
        done = subprocess.run([*CLI, "experiment", "table1", *tiny, *flags, "--out", str(tmp_path / where)],
                              capture_output=True, text=True, timeout=300)
        assert done.returncode == 0, done.stderr[-2000:]
        runs[where] = json.loads((tmp_path / where / "table1.json").read_text())
    assert "Dask cluster" in done.stdout
    assert runs["dask"]["before"] == runs["local"]["before"] and runs["dask"]["after"] == runs["local"]["after"]
    assert len(runs["dask"]["before"]) == 2 and "Dask cluster" in runs["dask"]["workers"]
    refused = subprocess.run([*CLI, "experiment", "calibration", *tiny, "--scheduler", cluster.scheduler_address],
                             capture_output=True, text=True, timeout=120)
    assert refused.returncode == 2 and "cannot run on Dask" in refused.stderr


def test_a_sigkilled_dask_worker_costs_only_its_batch_and_the_sweep_completes_the_same(tmp_path, own_cluster):
    from distributed import Client

    base = load_scenario("paper", {"run.train_steps": 100, "run.test_steps": 20})
    grid = sweep.parse_grid(["world.flee_distance=0.2,0.3,0.4,0.5"])
    cells, spec = sweep.plan_cells(base, grid), sweep.SweepSpec(grid, [0.0, 0.9], 4, 1)
    reference = sweep.run_sweep(cells, spec, tmp_path / "local", workers.LocalBackend(2), say=lambda _: None)
    with Client(own_cluster.scheduler_address) as client:
        before = set(client.run(os.getpid).values())
    done: list = []
    worker = threading.Thread(target=lambda: done.append(sweep.run_sweep(
        cells, spec, tmp_path / "dask", workers.DaskBackend(own_cluster.scheduler_address), say=lambda _: None)))
    worker.start()
    cells_dir = tmp_path / "dask" / "cells"
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and not (cells_dir.is_dir() and any(cells_dir.glob("*.json"))):
        time.sleep(0.02)
    finished_at_kill = len(list(cells_dir.glob("*.json")))
    os.kill(sorted(before)[0], signal.SIGKILL)        # a worker of the cluster this test started
    worker.join(timeout=240)
    assert 1 <= finished_at_kill < len(cells)         # killed mid-sweep
    assert done and results(done[0]) == results(reference)
    with Client(own_cluster.scheduler_address) as client:
        assert set(client.run(os.getpid).values()) != before      # the nanny replaced the killed worker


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
