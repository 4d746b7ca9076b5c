"""The paper's calibration: random-policy rollouts collect the four state variables, whose percentiles
become the LOW/HIGH label breakpoints; then each rule's cumulative firing share is reported.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from agent.fuzzy import Labels, firing_strengths
from agent.labels import INPUTS, labels_to_dict
from agent.policy import PolicyLabels
from common.config import Scenario
from prl.runner import ProgressFn, RunBatch

PLACEHOLDER = PolicyLabels(Labels((0.0, 0.0), (1.0, 1.0)), Labels((0.0, 0.0), (1.0, 1.0)))


@dataclass
class Calibration:
    labels: PolicyLabels
    firing_share: dict[str, np.ndarray]   # policy -> (4,) mean normalised firing strength
    samples: dict[str, int]

    def to_dict(self, scenario: Scenario) -> dict:
        m = scenario.model
        return {
            "scenario": scenario.name, "seed": scenario.run.seed, "runs": m.calibration_runs,
            "steps": m.calibration_steps, "percentiles": [m.calibration_low_pct, m.calibration_high_pct],
            "labels": labels_to_dict(self.labels),
            "firing_share": {k: v.tolist() for k, v in self.firing_share.items()},
            "samples": self.samples,
        }


def calibrate(scenario: Scenario, progress: ProgressFn | None = None) -> Calibration:
    """Run random-policy rollouts (the all-zero, tie-breaking policy) and derive the labels."""
    m = scenario.model
    seeds = [scenario.run.seed * 100_003 + i for i in range(m.calibration_runs)]
    team = RunBatch(scenario, PLACEHOLDER, seeds, [0.0] * len(seeds), test=True)
    collected: dict[str, list[tuple[np.ndarray, np.ndarray]]] = {"motion": [], "sensor": []}
    team.agents.on_features = lambda policy, a, b: collected[policy].append((a.ravel(), b.ravel()))
    team.run(m.calibration_steps, progress)
    built, shares, samples = {}, {}, {}
    for policy in INPUTS:
        first = np.concatenate([a for a, _ in collected[policy]])
        second = np.concatenate([b for _, b in collected[policy]])
        lows = [float(np.percentile(x, m.calibration_low_pct)) for x in (first, second)]
        highs = [float(np.percentile(x, m.calibration_high_pct)) for x in (first, second)]
        built[policy] = Labels(a=tuple(lows), b=tuple(highs))
        shares[policy] = firing_strengths(first, second, built[policy]).mean(axis=0)
        samples[policy] = int(first.size)
    return Calibration(PolicyLabels(**built), shares, samples)


def save_calibration(calibration: Calibration, scenario: Scenario, path: Path) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(calibration.to_dict(scenario), indent=2) + "\n")
