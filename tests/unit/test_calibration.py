"""Label calibration as a documented choice: random and on-policy (learned) calibrations and the provenance their
files record, determinism, the tie statistic, the built-in files, and the paper-tuned scenario."""

from __future__ import annotations

import contextlib
import json

import numpy as np
import pytest

from agent.fuzzy_pair import tied
from common.config import builtin_names, load_scenario
from common.errors import ScenarioError
from prl.experiments.label_calibration import calibrate

TINY = {"model.calibration_runs": 3, "model.calibration_steps": 40, "run.train_steps": 60}


LABEL_RTOL = 1e-9     # numpy's reduction kernels differ by CPU (SIMD), so labels made elsewhere differ in last bits


def assert_labels_close(fresh: dict, shipped: dict) -> None:
    """Labels computed here equal the shipped ones (made on another machine) within LABEL_RTOL, variable by variable."""
    assert {p: {v: set(ab) for v, ab in vs.items()} for p, vs in fresh.items()} == \
        {p: {v: set(ab) for v, ab in vs.items()} for p, vs in shipped.items()}
    for policy, variables in shipped.items():
        for var, breakpoints in variables.items():
            for name, value in breakpoints.items():
                got = fresh[policy][var][name]
                assert got == pytest.approx(value, rel=LABEL_RTOL), f"{policy}.{var}.{name}: {got} here, {value} shipped"


def test_the_label_tolerance_still_tells_a_different_calibration():
    s = load_scenario("paper")
    shipped = json.loads(s.calibration_path().read_text())["labels"]
    nudged = json.loads(json.dumps(shipped))
    nudged["sensor"]["s2"]["b"] *= 1 + 1e-6
    with pytest.raises(AssertionError, match="sensor.s2.b"):
        assert_labels_close(nudged, shipped)


def test_a_random_calibration_records_how_it_was_made():
    s = load_scenario("paper", {**TINY, "model.calibration_low_pct": 5.0, "model.calibration_high_pct": 99.0})
    made = calibrate(s).to_dict(s)
    assert {k: made[k] for k in ("policy", "rounds", "percentiles", "runs", "steps", "seed")} == {
        "policy": "random", "rounds": 0, "percentiles": [5.0, 99.0], "runs": 3, "steps": 40, "seed": 0}
    assert made["round_labels"] == [made["labels"]] and "train_steps" not in made


def test_on_policy_recalibration_records_every_round_and_is_deterministic_for_a_seed():
    s = load_scenario("paper", {**TINY, "model.calibration_policy": "learned", "model.calibration_rounds": 2,
                                "run.seed": 7})
    first, again = calibrate(s).to_dict(s), calibrate(s).to_dict(s)
    assert first == again
    assert first["policy"] == "learned" and first["rounds"] == 2 and len(first["round_labels"]) == 3
    assert first["train_steps"] == 60 and first["td_lambda"] == 0.0 and first["traces"] == "replacing"
    assert first["labels"] == first["round_labels"][-1] and first["round_labels"][0] != first["round_labels"][1]
    other = load_scenario("paper", {**TINY, "model.calibration_policy": "learned", "model.calibration_rounds": 2,
                                    "run.seed": 8})
    assert calibrate(other).to_dict(other)["labels"] != first["labels"]


@pytest.mark.parametrize("policy, rounds", [("learned", 0), ("random", 1)])
def test_a_policy_and_a_round_count_that_do_not_fit_are_refused(policy, rounds):
    with pytest.raises(ScenarioError, match="model.calibration_rounds"):
        load_scenario("paper", {"model.calibration_policy": policy, "model.calibration_rounds": rounds})


def test_the_tie_statistic_on_a_hand_made_case():
    values = np.array([[1.0, 3.0, 3.0, 0.0],      # two best: tied
                       [5.0, 3.0, 5.0, 9.0],      # one best (9)
                       [2.0, 2.0, 1.0, 0.0],      # tied best, but slot 1 is not valid: one best
                       [0.0, 0.0, 0.0, 0.0]])     # all equal: tied
    valid = np.array([[True] * 4, [True] * 4, [True, False, True, True], [True] * 4])
    assert tied(values, valid).tolist() == [True, False, False, True]


@pytest.mark.parametrize("name", builtin_names())
def test_every_built_in_calibration_file_records_how_it_was_made_and_fits_its_scenario(name):
    s = load_scenario(name)
    made = json.loads(s.calibration_path().read_text())
    m = s.model
    assert made["policy"] == m.calibration_policy and made["rounds"] == m.calibration_rounds
    assert made["percentiles"] == [m.calibration_low_pct, m.calibration_high_pct]
    assert made["runs"] == m.calibration_runs and made["steps"] == m.calibration_steps
    assert made["seed"] == s.run.seed and len(made["round_labels"]) == m.calibration_rounds + 1
    assert made["labels"] == made["round_labels"][-1]


def test_a_tiny_calibration_study_writes_its_table_and_its_paper_arm_is_table1s_learned_team(tmp_path):
    from prl.experiments.baselines import run_learned
    from prl.experiments.calibration_study import Arm, arm_scenario, run_calibration_study
    from prl.experiments.workers import LocalBackend

    s = load_scenario("paper", {"run.train_steps": 60, "run.test_steps": 30})      # the paper's calibration
    arms = [Arm(10.0, 90.0, 0, "replacing"), Arm(5.0, 99.0, 1, "replacing")]
    with contextlib.closing(LocalBackend(2)) as backend:
        data = run_calibration_study(s, 2, backend, tmp_path, arms)
    assert [a["arm"] for a in data["arms"]] == ["10/90, random, replacing", "5/99, 1 rounds, replacing"]
    assert set(data["baselines"]) == {"random", "greedy", "oracle"}
    shipped = json.loads(s.calibration_path().read_text())["labels"]
    assert_labels_close(data["arms"][0]["calibration"]["labels"], shipped)       # made on another CPU
    paper_arm = arm_scenario(s, arms[0], tmp_path / "arms")                       # this machine's own labels
    assert data["arms"][0]["lambda"]["0.5"]["reward"] == run_learned(paper_arm, 0.5, [0, 1])["reward"].tolist()
    assert data["arms"][1]["calibration"]["policy"] == "learned"
    assert len((tmp_path / "calibration.csv").read_text().splitlines()) == 1 + 2 * 3
    assert "| 5/99, 1 rounds, replacing | 0.9 |" in (tmp_path / "calibration.md").read_text()
    assert (tmp_path / "calibration.png").stat().st_size > 1000
