"""`prl experiment baselines`: the learned team against random, greedy and oracle teams, on the same seeds.

Every policy is tested on Table 1's greedy-test placements of seeds run.seed .. run.seed + runs - 1 for
run.test_steps cycles. `random`, `greedy` and `oracle` go through the PettingZoo environment (prl.env); the learned
teams (lambda 0, 0.5, 0.9) are trained for run.train_steps cycles and tested in batches by the in-process runner,
exactly as `prl experiment table1` does (the env reproduces it bit for bit: tests/test_env.py). Trained policy files
(`--trained FILE`, from `prl train-policy`) are flown through the env as the heuristics are. Every row also gives
its paired difference to greedy: the mean over seeds of (its reward - greedy's reward on the same seed).
"""

from __future__ import annotations

import csv
import json
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from agent.labels import load_labels
from agent.linear_policy import LinearPolicy
from common.config import Scenario
from common.errors import PrlError
from prl.env import UavParallelEnv
from prl.experiments import plots
from prl.experiments.intervals import mean_ci, ratio_ci
from prl.experiments.metrics import METRIC_DOCS, METRICS, team_metrics
from prl.experiments.runner import RunBatch, greedy_team
from prl.experiments.table1 import LAMBDAS, column_key
from prl.experiments.teams import OracleTeam, PolicyTeam, Team, greedy_heuristic_team, random_heuristic_team, run_episode
from prl.experiments.workers import Backend, call, report, run_pool, seed_chunks

HEURISTICS: dict[str, Callable[[], Team]] = {"random": random_heuristic_team, "greedy": greedy_heuristic_team,
                                              "oracle": OracleTeam}

def policy_names() -> list[str]:
    return [*HEURISTICS, *(f"learned λ={column_key(lam)}" for lam in LAMBDAS)]


def run_heuristic(scenario: Scenario, name: str, seeds: list[int]) -> dict[str, np.ndarray]:
    """One heuristic team's test on each seed, through the environment."""
    return _through_env(scenario, HEURISTICS[name], seeds)


def run_trained(scenario: Scenario, state: dict[str, Any], seeds: list[int]) -> dict[str, np.ndarray]:
    """A trained linear policy's test (its policy file's content `state`) on each seed, through the environment."""
    return _through_env(scenario, lambda: PolicyTeam(_linear(state, scenario), "linear"), seeds)


def load_trained(path: Path, scenario: Scenario) -> dict[str, Any]:
    """A policy file's content, refused (PrlError naming the file) if it does not load or fit the scenario."""
    try:
        state = json.loads(Path(path).read_text())
        _linear(state, scenario)
    except (OSError, ValueError) as exc:
        raise PrlError(f"--trained {path}: {exc}") from None
    return state


def _linear(state: dict[str, Any], scenario: Scenario) -> LinearPolicy:
    """The linear policy of a policy file's content, checked against the scenario (ValueError naming what does not
    fit)."""
    policy = LinearPolicy()
    policy.load(state)
    policy.check_scenario(scenario)
    return policy


def _through_env(scenario: Scenario, make_team: Callable[[], Team], seeds: list[int]) -> dict[str, np.ndarray]:
    env = UavParallelEnv(scenario, cycles=scenario.run.test_steps)
    rewards, tracked = [], []
    for seed in seeds:
        r, t = run_episode(env, make_team(), seed, placement="test")
        rewards.append(r)
        tracked.append(t)
        report(scenario.run.test_steps)
    return team_metrics(np.stack(rewards, axis=1), np.stack(tracked, axis=1))


def run_learned(scenario: Scenario, lam: float, seeds: list[int]) -> dict[str, np.ndarray]:
    """Train a batch of runs, then test them greedily (Table 1's "after learning"): the team metrics, plus the
    shares of tied move and align decisions in the test (`move_ties`, `align_ties`) and the largest |q| of
    training (`max_abs_q`)."""
    labels = load_labels(scenario)
    b, n = len(seeds), scenario.world.n_uavs
    progress = lambda cycles: report(cycles * b)  # noqa: E731
    team = RunBatch(scenario, labels, seeds, [lam] * b)
    train = team.run(scenario.run.train_steps, progress)
    test_team = greedy_team(scenario, labels, seeds, team.agents.motion.q, team.agents.sensor.q)
    test_team.agents.count_ties()
    test = test_team.run(scenario.run.test_steps, progress, keep_tracked=True)
    counted = test_team.agents.ties
    assert counted is not None and test.tracked is not None       # count_ties and keep_tracked made them
    ties = {f"{phase}_ties": counted[policy].reshape(b, n).sum(axis=1) / (scenario.run.test_steps * n)
            for phase, policy in (("move", "motion"), ("align", "sensor"))}
    max_q = np.maximum(np.abs(train.q_motion).max(axis=(0, 2, 3)), np.abs(train.q_sensor).max(axis=(0, 2, 3)))
    return {**team_metrics(test.truth_reward, test.tracked), **ties, "max_abs_q": max_q}


def learned_tasks(scenario: Scenario, chunks: list[list[int]]) -> list[tuple[Any, ...]]:
    """Pool tasks (function, scenario, lambda, seeds) of the learned teams, one per lambda and batch of seeds."""
    return [(run_learned, scenario, lam, c) for lam in LAMBDAS for c in chunks]


def heuristic_tasks(scenario: Scenario, chunks: list[list[int]]) -> list[tuple[Any, ...]]:
    """Pool tasks (function, scenario, policy name, seeds) of the heuristic teams."""
    return [(run_heuristic, scenario, name, c) for name in HEURISTICS for c in chunks]


def plan(scenario: Scenario, runs: int, jobs: int, trained: dict[str, dict[str, Any]] | None = None
         ) -> list[tuple[str, tuple[Any, ...]]]:
    """Every task with the row it fills, split into about `jobs` batches of seeds per policy; `trained`: the policy
    files' contents by row name."""
    chunks = seed_chunks(scenario.run.seed, runs, jobs)
    rows = [f"learned λ={column_key(lam)}" for lam in LAMBDAS for _ in chunks] + [n for n in HEURISTICS for _ in chunks]
    tasks = learned_tasks(scenario, chunks) + heuristic_tasks(scenario, chunks)
    for name, state in (trained or {}).items():
        rows += [name] * len(chunks)
        tasks += [(run_trained, scenario, state, c) for c in chunks]
    return list(zip(rows, tasks))


def total_work(scenario: Scenario, runs: int, trained: int = 0) -> int:
    r = scenario.run
    return runs * (len(LAMBDAS) * (r.train_steps + r.test_steps) + (len(HEURISTICS) + trained) * r.test_steps)


def run_baselines(scenario: Scenario, runs: int, backend: Backend, out: Path,
                  on_progress: Callable[[int, int], None] | None = None,
                  trained: dict[str, dict[str, Any]] | None = None) -> dict[str, Any]:
    """Run every policy on the same seeds, write baselines.{json,csv,md,png}; returns the json content. `trained`:
    policy files' contents by the row name they are reported under."""
    start = time.perf_counter()
    named = plan(scenario, runs, backend.workers, trained)
    results = run_pool(call, [task for _, task in named], backend, total_work(scenario, runs, len(trained or {})),
                       on_progress)
    policies: dict[str, dict[str, list[float]]] = {}
    for (name, _), result in zip(named, results):
        for metric in METRICS:
            policies.setdefault(name, {}).setdefault(metric, []).extend(result[metric].tolist())
    policies = {name: policies[name] for name in [*policy_names(), *(trained or {})]}
    data = {"runs": runs, "scenario": scenario.name, "seed": scenario.run.seed,
            "train_steps": scenario.run.train_steps, "test_steps": scenario.run.test_steps, "jobs": backend.workers,
            "elapsed_s": time.perf_counter() - start, "policies": policies}
    out.mkdir(parents=True, exist_ok=True)
    (out / "baselines.json").write_text(json.dumps(data, indent=2) + "\n")
    rows = table_rows(policies)
    _write_csv(rows, out / "baselines.csv")
    (out / "baselines.md").write_text(markdown(rows, data))
    plots.plot_baselines(rows, out / "baselines.png", f"{scenario.name}: {runs} runs, 95% CIs")
    return data


def table_rows(policies: dict[str, dict[str, list[float]]]) -> list[dict[str, Any]]:
    random_reward = np.array(policies["random"]["reward"])
    greedy_reward = np.array(policies["greedy"]["reward"])
    return [{"policy": name, **{m: mean_ci(np.array(v[m])) for m in METRICS},
             "ratio": ratio_ci(np.array(v["reward"]), random_reward),
             "vs_greedy": mean_ci(np.array(v["reward"]) - greedy_reward)} for name, v in policies.items()]


def _write_csv(rows: list[dict[str, Any]], path: Path) -> None:
    columns = (*METRICS, "ratio", "vs_greedy")
    names = {"ratio": "ratio_to_random", "vs_greedy": "reward_minus_greedy_paired"}
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["policy", *(f"{names.get(m, m)}{s}" for m in columns for s in ("", "_ci95_low", "_ci95_high"))])
        for r in rows:
            w.writerow([r["policy"], *(x for m in columns for x in (r[m].mean, r[m].low, r[m].high))])


def markdown(rows: list[dict[str, Any]], data: dict[str, Any]) -> str:
    lines = [f"Baselines: scenario `{data['scenario']}`, {data['runs']} runs per policy (seeds {data['seed']}.."
             f"{data['seed'] + data['runs'] - 1}), {data['test_steps']} test cycles; learned teams trained "
             f"{data['train_steps']} cycles. Mean [95% bootstrap CI]; {data['elapsed_s']:.1f} s on {data['jobs']} "
             "processes.", "",
             "| policy | " + " | ".join(METRIC_DOCS[m] for m in METRICS)
             + " | reward / random | reward − greedy (paired) |",
             "|---|" + "---|" * (len(METRICS) + 2)]
    for r in rows:
        cells = [f"{r[m].mean:.3f} [{r[m].low:.3f}, {r[m].high:.3f}]" for m in METRICS]
        ratio, diff = r["ratio"], r["vs_greedy"]
        lines.append(f"| {r['policy']} | " + " | ".join(cells) + f" | {ratio.mean:.2f}× [{ratio.low:.2f}, "
                     f"{ratio.high:.2f}] | {diff.mean:+.3f} [{diff.low:+.3f}, {diff.high:+.3f}] |")
    return "\n".join(lines) + "\n"
