"""`prl experiment calibration`: how the learned team depends on the calibration of its fuzzy labels.

Each arm is one calibration (the LOW/HIGH percentiles, random or on-policy rounds) and one trace kind. For each
arm the labels are calibrated as `prl calibrate` does, then the learned teams (lambda 0, 0.5, 0.9) are trained
and tested on the seeds of Table 1, and compared on the same seeds with the random, greedy and oracle teams of
the baselines experiment: mean test reward with 95% CIs, ratios, the paired difference to greedy, the shares of
move and align decisions whose best value was tied (in the greedy test), and the largest |q| reached in
training (divergence).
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

from common.config import Scenario, apply_overrides
from prl.experiments import plots
from prl.experiments.baselines import HEURISTICS, heuristic_tasks, learned_tasks
from prl.experiments.intervals import Estimate, mean_ci, ratio_ci
from prl.experiments.label_calibration import calibrate, save_calibration
from prl.experiments.table1 import LAMBDAS, column_key
from prl.experiments.workers import Backend, call, run_pool, seed_chunks


@dataclass(frozen=True)
class Arm:
    low: float
    high: float
    rounds: int                  # on-policy recalibration rounds (0: the paper's random-policy calibration)
    traces: str

    @property
    def name(self) -> str:
        return f"{self.low:g}/{self.high:g}, {'random' if not self.rounds else f'{self.rounds} rounds'}, {self.traces}"

    @property
    def slug(self) -> str:
        return f"p{self.low:g}-{self.high:g}_r{self.rounds}_{self.traces}"

    def overrides(self) -> dict[str, Any]:
        return {"model.calibration_low_pct": self.low, "model.calibration_high_pct": self.high,
                "model.calibration_policy": "learned" if self.rounds else "random",
                "model.calibration_rounds": self.rounds, "learning.traces": self.traces}


PERCENTILES = ((10.0, 90.0), (5.0, 95.0), (5.0, 99.0), (5.0, 99.9), (1.0, 99.9))
ROUND_PERCENTILES = ((10.0, 90.0), (5.0, 99.9))   # the pairs also run with on-policy rounds 1-3 (replacing traces)


def default_arms() -> list[Arm]:
    arms = [Arm(lo, hi, 0, traces) for traces in ("replacing", "accumulating") for lo, hi in PERCENTILES]
    return arms + [Arm(lo, hi, r, "replacing") for lo, hi in ROUND_PERCENTILES for r in (1, 2, 3)]


def arm_scenario(scenario: Scenario, arm: Arm, folder: Path) -> Scenario:
    """The scenario of an arm, pointing at the arm's calibration file in `folder`."""
    return apply_overrides(scenario, {**arm.overrides(),
                                      "model.calibration_file": str((folder / f"{arm.slug}.calibration.json")
                                                                    .resolve())})


def calibrate_arm(scenario: Scenario, arm: Arm, folder: Path) -> dict[str, Any]:
    """Calibrate one arm (a pool task) and write its calibration file; returns the file's content."""
    s = arm_scenario(scenario, arm, folder)
    result = calibrate(s)
    save_calibration(result, s, Path(s.model.calibration_file))
    return result.to_dict(s)


def total_work(scenario: Scenario, runs: int, arms: list[Arm]) -> int:
    """Run-cycles of the training and test tasks (the arms' calibrations come first, uncounted)."""
    r = scenario.run
    return runs * (len(arms) * len(LAMBDAS) * (r.train_steps + r.test_steps) + len(HEURISTICS) * r.test_steps)


def run_calibration_study(scenario: Scenario, runs: int, backend: Backend, out: Path, arms: list[Arm] | None = None,
                          on_progress: Callable[[int, int], None] | None = None) -> dict[str, Any]:
    """Calibrate every arm, train and test its learned teams and the heuristic teams on the same seeds; write
    calibration.{json,csv,md,png}; returns the json content."""
    arms = arms or default_arms()
    start = time.perf_counter()
    folder = out / "arms"
    folder.mkdir(parents=True, exist_ok=True)
    calibrations = run_pool(calibrate_arm, [(scenario, arm, folder) for arm in arms], backend, 0)
    chunks = seed_chunks(scenario.run.seed, runs, backend.workers)
    tasks, keys = [], []          # keys: (arm name, lambda column) of a learned task, (policy, "") of a heuristic
    for arm in arms:
        arm_tasks = learned_tasks(arm_scenario(scenario, arm, folder), chunks)
        tasks += arm_tasks
        keys += [(arm.name, column_key(lam)) for _, _, lam, _ in arm_tasks]
    baseline_tasks = heuristic_tasks(scenario, chunks)
    tasks += baseline_tasks
    keys += [(name, "") for _, _, name, _ in baseline_tasks]
    r = scenario.run
    results = run_pool(call, tasks, backend, total_work(scenario, runs, arms), on_progress)
    per_task: dict[tuple[str, str], dict[str, list[float]]] = {}
    for key, result in zip(keys, results):
        for metric, values in result.items():
            per_task.setdefault(key, {}).setdefault(metric, []).extend(np.asarray(values).tolist())
    data = {"runs": runs, "scenario": scenario.name, "seed": scenario.run.seed, "train_steps": r.train_steps,
            "test_steps": r.test_steps, "jobs": backend.workers, "elapsed_s": time.perf_counter() - start,
            "baselines": {name: per_task[(name, "")] for name in HEURISTICS},
            "arms": [{"arm": arm.name, **arm.overrides(), "calibration": cal,
                      "lambda": {column_key(lam): per_task[(arm.name, column_key(lam))] for lam in LAMBDAS}}
                     for arm, cal in zip(arms, calibrations)]}
    out.mkdir(parents=True, exist_ok=True)
    (out / "calibration.json").write_text(json.dumps(data, indent=2) + "\n")
    rows = table_rows(data)
    _write_csv(rows, out / "calibration.csv")
    (out / "calibration.md").write_text(markdown(rows, data))
    plots.plot_calibration_study(rows, data, out / "calibration.png")
    return data


def table_rows(data: dict[str, Any]) -> list[dict[str, Any]]:
    """One row per arm and lambda: reward CI, ratios to random/greedy/oracle, paired difference to greedy, tie
    share, largest |q|."""
    base = {name: np.array(v["reward"]) for name, v in data["baselines"].items()}
    rows = []
    for arm in data["arms"]:
        for lam, v in arm["lambda"].items():
            reward = np.array(v["reward"])
            rows.append({"arm": arm["arm"], "lambda": lam, "reward": mean_ci(reward),
                         "to_random": ratio_ci(reward, base["random"]), "to_greedy": ratio_ci(reward, base["greedy"]),
                         "to_oracle": ratio_ci(reward, base["oracle"]),
                         "minus_greedy": mean_ci(reward - base["greedy"]),
                         "move_ties": float(np.mean(v["move_ties"])), "align_ties": float(np.mean(v["align_ties"])),
                         "max_abs_q": float(np.max(v["max_abs_q"]))})
    return rows


def _fmt(e: Estimate, digits: int = 2, suffix: str = "") -> str:
    return f"{e.mean:.{digits}f}{suffix} [{e.low:.{digits}f}, {e.high:.{digits}f}]"


def _write_csv(rows: list[dict[str, Any]], path: Path) -> None:
    estimates = ("reward", "to_random", "to_greedy", "to_oracle", "minus_greedy")
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["arm", "lambda", *(f"{m}{s}" for m in estimates for s in ("", "_ci95_low", "_ci95_high")),
                    "move_ties", "align_ties", "max_abs_q"])
        for r in rows:
            w.writerow([r["arm"], r["lambda"], *(x for m in estimates for x in (r[m].mean, r[m].low, r[m].high)),
                        r["move_ties"], r["align_ties"], r["max_abs_q"]])


def markdown(rows: list[dict[str, Any]], data: dict[str, Any]) -> str:
    b = {name: mean_ci(np.array(v["reward"])) for name, v in data["baselines"].items()}
    lines = [f"Calibration study: scenario `{data['scenario']}`, {data['runs']} runs per arm and λ (seeds "
             f"{data['seed']}..{data['seed'] + data['runs'] - 1}), {data['train_steps']} training and "
             f"{data['test_steps']} test cycles; {data['elapsed_s']:.0f} s on {data['jobs']} processes. Baselines on "
             f"the same seeds: random {_fmt(b['random'], 3)}, greedy {_fmt(b['greedy'], 3)}, oracle "
             f"{_fmt(b['oracle'], 3)}. Mean [95% bootstrap CI].", "",
             "| arm (percentiles, calibration, traces) | λ | test reward | / random | / greedy | / oracle | "
             "learned − greedy (paired) | tied moves | tied aligns | max abs q |", "|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['arm']} | {r['lambda']} | {_fmt(r['reward'], 3)} | {_fmt(r['to_random'], 2, '×')} | "
                     f"{_fmt(r['to_greedy'], 2, '×')} | {_fmt(r['to_oracle'], 2, '×')} | "
                     f"{_fmt(r['minus_greedy'], 2)} | {100 * r['move_ties']:.1f}% | {100 * r['align_ties']:.1f}% | "
                     f"{r['max_abs_q']:.3g} |")
    return "\n".join(lines) + "\n"
