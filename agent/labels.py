"""Calibration files: the LOW/HIGH label breakpoints of both rule bases, as written by `prl calibrate`."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from agent.fuzzy import Labels
from agent.fuzzy_pair import PolicyLabels
from common.config import Scenario
from common.errors import CalibrationError

INPUTS = {"motion": ("x1", "x2"), "sensor": ("s1", "s2")}


def calibration_path(scenario: Scenario) -> Path:
    """Where the scenario's calibration file is (Scenario.calibration_path), or CalibrationError."""
    found = scenario.calibration_path()
    if found is None:
        raise CalibrationError(f"{scenario.source}: model.calibration_file: {scenario.model.calibration_file} not "
                               f"found (run `prl calibrate` to make one)")
    return found


def labels_to_dict(labels: PolicyLabels) -> dict[str, Any]:
    return {policy: {name: {"a": getattr(labels, policy).a[i], "b": getattr(labels, policy).b[i]}
                     for i, name in enumerate(names)} for policy, names in INPUTS.items()}


def labels_from_dict(data: dict[str, Any], source: str) -> PolicyLabels:
    try:
        built = {}
        for policy, names in INPUTS.items():
            pairs = [(float(data[policy][n]["a"]), float(data[policy][n]["b"])) for n in names]
            built[policy] = Labels(a=(pairs[0][0], pairs[1][0]), b=(pairs[0][1], pairs[1][1]))
    except (KeyError, TypeError, ValueError) as exc:
        raise CalibrationError(f"{source}: malformed calibration ({type(exc).__name__}: {exc})") from None
    return PolicyLabels(**built)


def load_labels(scenario: Scenario) -> PolicyLabels:
    """The calibrated labels the scenario refers to."""
    path = calibration_path(scenario)
    try:
        data = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise CalibrationError(f"{path}: cannot read calibration: {exc}") from None
    return labels_from_dict(data.get("labels", {}), str(path))
