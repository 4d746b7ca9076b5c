"""The calibration of the fuzzy labels: rollouts collect the four state variables, whose percentiles become the
LOW/HIGH label breakpoints; then each rule's cumulative firing share is reported. The paper's rollouts are a
random policy's (`model.calibration_policy = "random"`); a learned calibration recalibrates on the trained team's
own greedy rollouts, `model.calibration_rounds` times.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from agent.fuzzy import Labels, firing_strengths
from agent.fuzzy_pair import PolicyLabels
from agent.labels import INPUTS, labels_to_dict
from common.config import Scenario
from prl.experiments.runner import ProgressFn, RunBatch, greedy_team

PLACEHOLDER = PolicyLabels(Labels((0.0, 0.0), (1.0, 1.0)), Labels((0.0, 0.0), (1.0, 1.0)))


@dataclass
class Calibration:
    labels: PolicyLabels                   # the last round's: what the calibration file holds
    firing_share: dict[str, np.ndarray]   # policy -> (4,) mean normalised firing strength
    samples: dict[str, int]
    rounds: list[PolicyLabels]             # round 0 (random rollouts), then each on-policy round's

    def to_dict(self, scenario: Scenario) -> dict:
        """The calibration file: the labels and how they were made."""
        m, r, lc = scenario.model, scenario.run, scenario.learning
        made = {"policy": m.calibration_policy, "rounds": m.calibration_rounds}
        if m.calibration_rounds:
            made.update(train_steps=r.train_steps, td_lambda=lc.td_lambda, traces=lc.traces)
        return {
            "scenario": scenario.name, "seed": r.seed, "runs": m.calibration_runs, "steps": m.calibration_steps,
            "percentiles": [m.calibration_low_pct, m.calibration_high_pct], **made,
            "labels": labels_to_dict(self.labels),
            "round_labels": [labels_to_dict(labels) for labels in self.rounds],
            "firing_share": {k: v.tolist() for k, v in self.firing_share.items()},
            "samples": self.samples,
        }


def calibration_work(scenario: Scenario) -> int:
    """Cycles `calibrate` runs, for a progress display."""
    m = scenario.model
    return m.calibration_steps * (m.calibration_rounds + 1) + scenario.run.train_steps * m.calibration_rounds


def calibrate(scenario: Scenario, progress: ProgressFn | None = None) -> Calibration:
    """The labels from random-policy rollouts (the all-zero, tie-breaking policy); with a learned calibration,
    then `calibration_rounds` times: train a team with the last labels, recalibrate on its greedy rollouts."""
    m = scenario.model
    seeds = [scenario.run.seed * 100_003 + i for i in range(m.calibration_runs)]
    labels, shares, samples = _from_rollouts(scenario, greedy_team(scenario, PLACEHOLDER, seeds, None, None),
                                             progress)
    rounds = [labels]
    for _ in range(m.calibration_rounds):
        trained = RunBatch(scenario, labels, seeds, [scenario.learning.td_lambda] * len(seeds))
        trained.run(scenario.run.train_steps, progress)
        team = greedy_team(scenario, labels, seeds, trained.agents.motion.q, trained.agents.sensor.q)
        labels, shares, samples = _from_rollouts(scenario, team, progress)
        rounds.append(labels)
    return Calibration(labels, shares, samples, rounds)


def _from_rollouts(scenario: Scenario, team: RunBatch, progress: ProgressFn | None
                   ) -> tuple[PolicyLabels, dict[str, np.ndarray], dict[str, int]]:
    """Labels at the scenario's percentiles of the state variables `team` meets in `calibration_steps` cycles,
    each rule's firing share under them, and the sample counts."""
    m = scenario.model
    collected: dict[str, list[tuple[np.ndarray, np.ndarray]]] = {"motion": [], "sensor": []}
    team.agents.on_features = lambda policy, a, b: collected[policy].append((a.ravel(), b.ravel()))
    team.run(m.calibration_steps, progress)
    built, shares, samples = {}, {}, {}
    for policy in INPUTS:
        first = np.concatenate([a for a, _ in collected[policy]])
        second = np.concatenate([b for _, b in collected[policy]])
        low_1, low_2 = (float(np.percentile(x, m.calibration_low_pct)) for x in (first, second))
        high_1, high_2 = (float(np.percentile(x, m.calibration_high_pct)) for x in (first, second))
        built[policy] = Labels(a=(low_1, low_2), b=(high_1, high_2))
        shares[policy] = firing_strengths(first, second, built[policy]).mean(axis=0)
        samples[policy] = int(first.size)
    return PolicyLabels(**built), shares, samples


def save_calibration(calibration: Calibration, scenario: Scenario, path: Path) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(calibration.to_dict(scenario), indent=2) + "\n")
