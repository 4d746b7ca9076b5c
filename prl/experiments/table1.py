"""`prl experiment table1`: the paper's Table 1, with Figures 2-4 and learning curves.

For each lambda in {0, 0.5, 0.9}: `runs` independent training runs (distinct seeds), each followed
by a greedy test; plus the all-zero-Q policy ("before learning") tested on the same seeds. The
runs are split into batches computed in parallel worker processes.
"""

from __future__ import annotations

import csv
import json
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from agent.labels import load_labels
from common.config import Scenario
from prl.experiments import plots
from prl.experiments.intervals import Estimate, mean_ci, ratio_ci
from prl.experiments.metrics import run_means
from prl.experiments.runner import Snapshot, evaluate, train_and_test
from prl.experiments.workers import Backend, report, run_pool, seed_chunks

LAMBDAS = (0.0, 0.5, 0.9)
PAPER: dict[str, Any] = {"before": 1.1, "after": {"0": 2.55, "0.5": 2.52, "0.9": 2.25}}

@dataclass
class Task:
    lam: float | None          # None: the all-zero "before learning" policy
    seeds: list[int]
    train_steps: int
    test_steps: int
    keep_detail: bool          # return run 0's q history and snapshot (for the figures)


@dataclass
class TaskResult:
    lam: float | None
    seeds: list[int]
    test_reward: np.ndarray            # (B,) mean over test cycles and UAVs
    train_curve: np.ndarray | None     # (train_steps, B) mean over UAVs
    q_sensor: np.ndarray | None        # (train_steps, 4) UAV 1 of run 0
    q_motion: np.ndarray | None
    snapshot: Snapshot | None


def column_key(lam: float) -> str:
    return f"{lam:g}"


def run_task(scenario: Scenario, task: Task) -> TaskResult:
    """Compute one batch of runs (in a worker process or inline)."""
    labels = load_labels(scenario)
    width = len(task.seeds)
    progress = lambda cycles: report(cycles * width)  # noqa: E731
    if task.lam is None:
        rewards = evaluate(scenario, labels, task.seeds, None, None, task.test_steps, progress)
        return TaskResult(None, task.seeds, run_means(rewards), None, None, None, None)
    outcome = train_and_test(scenario, labels, task.seeds, [task.lam] * width, task.train_steps,
                             task.test_steps, progress)
    tr = outcome.train
    return TaskResult(task.lam, task.seeds, run_means(outcome.test_reward), tr.truth_reward.mean(axis=2),
                      tr.q_sensor[:, 0, 0].copy() if task.keep_detail else None,
                      tr.q_motion[:, 0, 0].copy() if task.keep_detail else None,
                      outcome.snapshot if task.keep_detail else None)


def plan(runs: int, train_steps: int, test_steps: int, base_seed: int, jobs: int) -> list[Task]:
    """Split every column's runs into about `jobs` batches of consecutive seeds."""
    chunks = seed_chunks(base_seed, runs, jobs)
    tasks = [Task(lam, chunk, train_steps, test_steps, i == 0) for lam in LAMBDAS for i, chunk in enumerate(chunks)]
    tasks += [Task(None, chunk, 0, test_steps, False) for chunk in chunks]
    return tasks


def total_work(scenario: Scenario, runs: int, train_steps: int, jobs: int) -> int:
    """Run-cycles the experiment computes, for the progress display."""
    tasks = plan(runs, train_steps, scenario.run.test_steps, scenario.run.seed, jobs)
    return sum(len(t.seeds) * (t.train_steps + t.test_steps) for t in tasks)


def run_table1(scenario: Scenario, runs: int, train_steps: int, backend: Backend,
               on_progress: Callable[[int, int], None] | None = None) -> list[TaskResult]:
    """Run every task on `backend`; on_progress(done, total) is called as run-cycles complete."""
    tasks = plan(runs, train_steps, scenario.run.test_steps, scenario.run.seed, backend.workers)
    return run_pool(run_task, [(scenario, t) for t in tasks], backend,
                    total_work(scenario, runs, train_steps, backend.workers), on_progress,
                    [len(t.seeds) * (t.train_steps + t.test_steps) for t in tasks])


def write_outputs(scenario: Scenario, results: list[TaskResult], runs: int, train_steps: int, out: Path,
                  elapsed_s: float, backend: Backend) -> dict[str, Any]:
    """Write table1.json/.csv/.md and the figures; returns the table1.json content."""
    out.mkdir(parents=True, exist_ok=True)
    before = np.concatenate([r.test_reward for r in results if r.lam is None])
    after = {column_key(lam): np.concatenate([r.test_reward for r in results if r.lam == lam]) for lam in LAMBDAS}
    table = {"runs": runs, "steps": train_steps, "test_steps": scenario.run.test_steps,
             "before": before.tolist(), "after": {k: v.tolist() for k, v in after.items()}, "paper": PAPER,
             "scenario": scenario.name, "seed": scenario.run.seed, "elapsed_s": elapsed_s, "jobs": backend.workers,
             "workers": backend.describe()}
    (out / "table1.json").write_text(json.dumps(table, indent=2) + "\n")
    rows = table_rows(before, after)
    _write_csv(rows, out / "table1.csv")
    (out / "table1.md").write_text(_markdown(rows, runs, train_steps, scenario))
    _write_figures(scenario, results, out)
    return table


def table_rows(before: np.ndarray, after: dict[str, np.ndarray]) -> list[dict[str, Any]]:
    b = mean_ci(before)
    rows = [{"column": "before", "estimate": b, "ratio": None, "paper": PAPER["before"], "paper_ratio": 1.0,
             "overlaps_before": None}]
    for key, values in after.items():
        est = mean_ci(values)
        paper = PAPER["after"][key]
        rows.append({"column": f"lambda={key}", "estimate": est, "ratio": ratio_ci(values, before),
                     "paper": paper, "paper_ratio": paper / PAPER["before"], "overlaps_before": est.overlaps(b)})
    return rows


def _write_csv(rows: list[dict[str, Any]], path: Path) -> None:
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["column", "mean", "ci95_low", "ci95_high", "ratio", "ratio_ci95_low", "ratio_ci95_high",
                    "paper", "paper_ratio", "ci_overlaps_before"])
        for r in rows:
            e: Estimate = r["estimate"]
            ratio: Estimate | None = r["ratio"]
            w.writerow([r["column"], e.mean, e.low, e.high, *(3 * [""] if ratio is None else
                        [ratio.mean, ratio.low, ratio.high]), r["paper"], r["paper_ratio"],
                        "" if r["overlaps_before"] is None else r["overlaps_before"]])


def _markdown(rows: list[dict[str, Any]], runs: int, train_steps: int, scenario: Scenario) -> str:
    lines = [f"Table 1 reproduction: scenario `{scenario.name}`, {runs} runs per column, {train_steps} training "
             f"cycles, {scenario.run.test_steps} greedy test cycles; mean ± half-width of the 95% bootstrap CI.", "",
             "| policy | avg reward (ours) | 95% CI | after / before (ours) | paper | after / before (paper) |",
             "|---|---|---|---|---|---|"]
    for r in rows:
        e, ratio = r["estimate"], r["ratio"]
        ours = "1" if ratio is None else f"{ratio.mean:.2f}× [{ratio.low:.2f}, {ratio.high:.2f}]"
        name = "before learning" if r["column"] == "before" else f"after learning, λ = {r['column'][7:]}"
        lines.append(f"| {name} | {e.mean:.3f} | [{e.low:.3f}, {e.high:.3f}] | {ours} | {r['paper']:.2f} | "
                     f"{r['paper_ratio']:.2f}× |")
    return "\n".join(lines) + "\n"


def _write_figures(scenario: Scenario, results: list[TaskResult], out: Path) -> None:
    detail = {r.lam: r for r in results if r.lam is not None and r.q_sensor is not None}
    curves = {f"λ = {column_key(lam)}": np.concatenate([r.train_curve for r in results if r.lam == lam], axis=1)
              for lam in LAMBDAS}
    plots.plot_learning_curves(curves, out / "learning_curve.png",
                               f"{scenario.name}: reward during training (mean over runs, 95% band)")
    for lam, d in detail.items():
        assert d.q_sensor is not None and d.q_motion is not None     # a task that kept its detail has both
        key = column_key(lam)
        plots.plot_q_values(d.q_sensor, out / f"fig3_sensor_q_lambda{key}.png",
                            f"Figure 3: sensor-allocation q-values, UAV 1, seed {d.seeds[0]} (λ = {key})")
        plots.plot_q_values(d.q_motion, out / f"fig4_motion_q_lambda{key}.png",
                            f"Figure 4: motion q-values, UAV 1, seed {d.seeds[0]} (λ = {key})")
    first = detail[LAMBDAS[0]]
    snap = first.snapshot
    assert snap is not None                 # kept with the detail
    plots.plot_arena(scenario, snap.uav_pos, snap.target_pos, snap.target_values, snap.aim, snap.tracked,
                     out / "fig2_arena.png", f"Figure 2: arena after {snap.step} training cycles (λ = {first.lam:g})")


def timed_table1(scenario: Scenario, runs: int, train_steps: int, backend: Backend, out: Path,
                 on_progress: Callable[[int, int], None] | None = None) -> tuple[dict[str, Any], float]:
    start = time.perf_counter()
    results = run_table1(scenario, runs, train_steps, backend, on_progress)
    elapsed = time.perf_counter() - start
    return write_outputs(scenario, results, runs, train_steps, out, elapsed, backend), elapsed
