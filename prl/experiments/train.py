"""`prl train`: one training run and its greedy test, written to an output folder.

Writes summary.json (the contract shared with the distributed runtime), metrics.csv (one row per
cycle), a checkpoint per UAV and the plots (reward curve, Figures 2-4).
"""

from __future__ import annotations

import csv
import json
from pathlib import Path
from typing import Any

import numpy as np

from agent.checkpoint import Checkpoint, checkpoint_name, save_checkpoint
from agent.labels import load_labels
from common.config import Scenario
from common.exact_sum import exact_mean
from common.summary import summary_dict
from prl.experiments import plots
from prl.experiments.runner import Outcome, ProgressFn, train_and_test

IN_PROCESS_RUN = "in-process"   # the run id of checkpoints `prl train` writes


def run_train(scenario: Scenario, out: Path, progress: ProgressFn | None = None) -> dict[str, Any]:
    """Train and test one run of `scenario` and write everything into `out`; returns the summary."""
    r, lc = scenario.run, scenario.learning
    labels = load_labels(scenario)
    outcome = train_and_test(scenario, labels, [r.seed], [lc.td_lambda], r.train_steps, r.test_steps, progress)
    out.mkdir(parents=True, exist_ok=True)
    avg_train = exact_mean(outcome.train.truth_reward.ravel().tolist(), outcome.train.truth_reward.size)
    avg_test = exact_mean(outcome.test_reward.ravel().tolist(), outcome.test_reward.size)
    summary = summary_dict(r.seed, lc.td_lambda, r.train_steps, avg_train, avg_test,
                           outcome.q_motion, outcome.q_sensor, scenario=scenario.name, runner="in-process",
                           test_steps=r.test_steps)
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    _write_checkpoints(scenario, outcome, out / "checkpoints")
    _write_metrics(outcome, out / "metrics.csv")
    _write_plots(scenario, outcome, out)
    return summary


def _write_checkpoints(scenario: Scenario, outcome: Outcome, folder: Path) -> None:
    for k in range(scenario.world.n_uavs):
        ckpt = Checkpoint.of(scenario, k + 1, IN_PROCESS_RUN, scenario.run.train_steps, float(outcome.epsilon[k]),
                             outcome.q_motion[k], outcome.q_sensor[k])
        save_checkpoint(ckpt, folder / checkpoint_name(k + 1))


def _write_metrics(outcome: Outcome, path: Path) -> None:
    tr = outcome.train
    n = tr.reward.shape[2]
    header = ["phase", "step", "reward_mean"] + [f"reward_uav{k + 1}" for k in range(n)]
    header += [f"epsilon_uav{k + 1}" for k in range(n)]
    for policy in ("sensor", "motion"):
        header += [f"{policy}_q{r + 1}_uav{k + 1}" for k in range(n) for r in range(4)]
        header += [f"{policy}_td_uav{k + 1}" for k in range(n)]
    with path.open("w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(header)
        for t in range(tr.reward.shape[0]):
            row: list[Any] = ["train", t, tr.reward[t, 0].mean(), *tr.reward[t, 0], *tr.epsilon[t, 0]]
            for q, td in ((tr.q_sensor, tr.td_sensor), (tr.q_motion, tr.td_motion)):
                row += [*q[t, 0].ravel(), *td[t, 0]]
            writer.writerow([repr(float(x)) if isinstance(x, (float, np.floating)) else x for x in row])
        blank = [""] * (len(header) - 3 - n)
        for t in range(outcome.test_reward.shape[0]):
            writer.writerow(["test", t, repr(float(outcome.test_reward[t, 0].mean())),
                             *(repr(float(x)) for x in outcome.test_reward[t, 0]), *blank])


def _write_plots(scenario: Scenario, outcome: Outcome, out: Path) -> None:
    tr, snap = outcome.train, outcome.snapshot
    lam = scenario.learning.td_lambda
    if tr.reward.shape[0]:
        plots.plot_learning_curves({f"training, lambda = {lam:g}": tr.reward.mean(axis=2)}, out / "reward.png",
                                   f"{scenario.name}: reward during training (seed {scenario.run.seed})")
        plots.plot_q_values(tr.q_sensor[:, 0, 0], out / "fig3_sensor_q.png",
                            f"Sensor-allocation q-values, UAV 1 (lambda = {lam:g})")
        plots.plot_q_values(tr.q_motion[:, 0, 0], out / "fig4_motion_q.png",
                            f"Motion q-values, UAV 1 (lambda = {lam:g})")
    plots.plot_arena(scenario, snap.uav_pos, snap.target_pos, snap.target_values, snap.aim, snap.tracked,
                     out / "fig2_arena.png", f"{scenario.name}: arena at cycle {snap.step}")
