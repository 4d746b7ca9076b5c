"""`prl bench sweep`: one small sweep on the local backend and through a 2-worker local Dask cluster (127.0.0.1,
free ports), in one run: both times and their ratio, the engine's overhead."""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

from common.config import load_scenario
from prl.bench.report import report
from prl.experiments import sweep
from prl.experiments.workers import DaskBackend, LocalBackend


def bench_sweep(cells_per_field: int = 2, runs: int = 8, workers: int = 2, steps: int | None = None
                ) -> dict[str, float]:
    """`steps` (default the paper's 1500 + 500) shortens training to `steps` and the test to half of it."""
    from distributed import LocalCluster

    base = load_scenario("paper", {"run.train_steps": steps, "run.test_steps": max(1, steps // 2)} if steps else None)
    grid = sweep.parse_grid([f"world.flee_distance={','.join(str(0.2 + 0.1 * i) for i in range(cells_per_field))}",
                             f"model.move_step={','.join(str(0.1 + 0.1 * i) for i in range(cells_per_field))}"])
    cells = sweep.plan_cells(base, grid)
    spec = sweep.SweepSpec(grid, [0.0, 0.5, 0.9], runs, sweep.default_batch(runs, workers))
    times = {}
    with tempfile.TemporaryDirectory() as tmp:
        start = time.perf_counter()
        local = sweep.run_sweep(cells, spec, Path(tmp) / "local", LocalBackend(workers), say=lambda _: None)
        times["local"] = time.perf_counter() - start
        with LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, host="127.0.0.1",
                          scheduler_port=0, dashboard_address="127.0.0.1:0") as cluster:
            start = time.perf_counter()
            dask = sweep.run_sweep(cells, spec, Path(tmp) / "dask", DaskBackend(cluster.scheduler_address),
                                   say=lambda _: None)
            times["dask"] = time.perf_counter() - start
    same = [r["results"] for r in local] == [r["results"] for r in dask]
    figures = {"sweep_cells": len(cells), "sweep_runs_per_column": runs, "sweep_local_s": times["local"],
               "sweep_dask_s": times["dask"], "sweep_dask_over_local": times["dask"] / times["local"],
               "sweep_results_identical": float(same)}
    report("sweep", f"sweep of {len(cells)} cells x 4 columns x {runs} runs: local vs Dask ({workers} workers)",
           figures, {"cells": len(cells), "runs": runs, "workers": workers, "train_steps": base.run.train_steps})
    return figures
