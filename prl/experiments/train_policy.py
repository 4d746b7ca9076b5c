"""`prl train-policy`: the shared linear policy (agent/linear_policy.py) trained on the vector env by the
cross-entropy method.

Each generation draws `population` weight vectors around the current mean (Gaussian, per-weight spread), flies
each on the same `envs` worlds for `cycles` cycles (one vector env of population x envs worlds, env p E + e seeded
like env e of every other candidate, so candidates are compared on the same worlds), and moves the mean and spread
to the `elite` best by mean reward per UAV-cycle. It starts at the greedy policy's weights. The worlds are the
training placements of seeds no test uses (`TRAIN_SEEDS` on), fresh each generation; the score a policy is reported
with comes from `prl experiment baselines --trained FILE`, on Table 1's test placements.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from agent.linear_policy import ALIGN_FEATURES, GREEDY, MOVE_FEATURES, Features, LinearPolicy, geometry_of
from common.config import Scenario
from prl.experiments.training_plan import TrainingPlan
from world.vector_env import UavVectorEnv

TRAIN_SEEDS = 1_000_000          # the first training world's seed: far from the test seeds (run.seed ..)
N_ALIGN = len(ALIGN_FEATURES)


@dataclass
class Generation:
    mean_reward: float       # the mean's candidates: the population's mean score
    best_reward: float
    elite_reward: float


def evaluate(env: UavVectorEnv, features: Features, weights: np.ndarray, seeds: list[int], cycles: int) -> np.ndarray:
    """(P,) mean reward per UAV-cycle of each weight vector (P, 8) on the same worlds `seeds` (E of them), flown in
    `env` (P E worlds)."""
    p, e, n = weights.shape[0], len(seeds), env.n
    env.reset(seed=seeds * p)
    rows = np.repeat(weights, e * n, axis=0)                                   # (P E N, 8), row b N + k - 1
    total = np.zeros(p * e)
    for _ in range(2 * cycles):
        actions = features.choose(env.decision(), rows[:, :N_ALIGN], rows[:, N_ALIGN:])
        _, rewards, _, _, _ = env.step(actions.reshape(p * e, n))
        total += rewards.sum(axis=1)
    return total.reshape(p, e).mean(axis=1) / (n * cycles)


def train_linear(scenario: Scenario, plan: TrainingPlan, on_generation: Callable[[int, Generation], None] | None = None
                 ) -> LinearPolicy:
    """The cross-entropy search of the module docstring; the policy at the final mean, with its training record."""
    plan.check(scenario)
    start = time.perf_counter()
    rng = np.random.default_rng(plan.seed)
    names = [*ALIGN_FEATURES, *MOVE_FEATURES]
    mean = np.array([GREEDY["align"][f] for f in ALIGN_FEATURES] + [GREEDY["move"][f] for f in MOVE_FEATURES])
    spread = np.full(len(names), plan.spread)
    env = UavVectorEnv(scenario, plan.population * plan.envs, cycles=plan.cycles)
    features = Features(geometry_of(scenario))
    history = []
    for g in range(plan.generations):
        seeds = [TRAIN_SEEDS + g * plan.envs + e for e in range(plan.envs)]
        population = mean + spread * rng.standard_normal((plan.population, len(names)))
        population[0] = mean                                      # the mean itself is always scored
        scores = evaluate(env, features, population, seeds, plan.cycles)
        elite = population[np.argsort(-scores, kind="stable")[:plan.elite]]
        record = Generation(float(scores[0]), float(scores.max()), float(np.sort(scores)[-plan.elite:].mean()))
        history.append(asdict(record))
        mean, spread = elite.mean(axis=0), np.maximum(elite.std(axis=0), plan.min_spread)
        if on_generation:
            on_generation(g, record)
    weights = {"align": dict(zip(ALIGN_FEATURES, mean[:N_ALIGN].tolist())),
               "move": dict(zip(MOVE_FEATURES, mean[N_ALIGN:].tolist()))}
    trained: dict[str, Any] = {"scenario": scenario.name, "scenario_fingerprint": scenario.fingerprint,
                               "method": "cross-entropy", "plan": asdict(plan), "first_seed": TRAIN_SEEDS,
                               "elapsed_s": round(time.perf_counter() - start, 1), "generations": history}
    return LinearPolicy(weights, geometry_of(scenario), trained)
