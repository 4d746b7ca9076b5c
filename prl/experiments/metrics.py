"""What a team achieves over a test, per run: the measures the baselines experiment compares.

- `reward`: the paper's team reward, per UAV-cycle (the mean of every UAV's reward over the test, as Table 1);
- `coverage`: the share of targets in at least one UAV's tracked set, averaged over cycles;
- `redundancy`: of the targets tracked, the share tracked by two or more UAVs (summed over the test's cycles);
- `tracked_per_uav`: the targets in a UAV's tracked set, averaged over cycles and UAVs.
"""

from __future__ import annotations

import numpy as np

from common.exact_sum import exact_mean

METRICS = ("reward", "coverage", "redundancy", "tracked_per_uav")
METRIC_DOCS = {"reward": "team reward per UAV-cycle", "coverage": "share of targets tracked",
               "redundancy": "share of tracked targets held by 2+ UAVs", "tracked_per_uav": "targets per UAV"}


def team_metrics(rewards: np.ndarray, tracked: np.ndarray) -> dict[str, np.ndarray]:
    """Each metric (B,) from the rewards (cycles, B, N) and tracked sets (cycles, B, N, T) of B runs."""
    counts = tracked.sum(axis=2)                                     # (cycles, B, T) UAVs holding each target
    held = (counts >= 1).sum(axis=(0, 2))
    return {"reward": run_means(rewards),
            "coverage": (counts >= 1).mean(axis=(0, 2)),
            "redundancy": (counts >= 2).sum(axis=(0, 2)) / np.maximum(held, 1),
            "tracked_per_uav": tracked.sum(axis=3).mean(axis=(0, 2))}


def run_means(rewards: np.ndarray) -> np.ndarray:
    """Each run's mean reward (B,) over its cycles and UAVs (cycles, B, N), correctly rounded: the same bits
    however the runs were batched."""
    return np.array([exact_mean(rewards[:, b].ravel().tolist(), rewards[:, b].size) for b in range(rewards.shape[1])])
