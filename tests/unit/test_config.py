"""Scenario loading, overrides and the errors a broken scenario gets."""

import math

import pytest

from common.config import builtin_names, load_scenario, parse_override
from common.errors import ScenarioError


def test_paper_scenario_holds_the_papers_setting(paper):
    w, lc = paper.world, paper.learning
    assert (w.arena_side, w.n_uavs, w.n_targets, w.camera_fov_deg, w.step_s) == (2.0, 3, 6, 60.0, 1.2)
    assert sorted(w.target_values) == [1, 1, 1, 3, 3, 3]
    assert (lc.alpha, lc.gamma, lc.epsilon_decay) == (0.75, 0.9, 0.998)
    assert paper.run.train_steps == 1500 and w.rerandomize_cycles == 50
    assert math.isinf(w.camera_range)
    assert "paper" in builtin_names()


def test_overrides_apply_and_validate(paper):
    s = paper.replace(**{"world.flee_distance": 0.4, "alpha": 0.5})
    assert s.world.flee_distance == 0.4 and s.learning.alpha == 0.5
    assert parse_override("run.clock=lockstep") == ("run.clock", "lockstep")
    assert parse_override("world.target_values=[1, 2]") == ("world.target_values", [1, 2])
    with pytest.raises(ScenarioError, match="learning.alpha: expected float <= 1.0, got 1.5"):
        paper.replace(**{"alpha": 1.5})
    with pytest.raises(ScenarioError, match="nosuch: unknown field"):
        paper.replace(nosuch=1)


@pytest.mark.parametrize("text,message", [
    ("[world]\nn_uavz = 3\n", "world.n_uavz: unknown field"),
    ("[world]\n\"n-uavs\" = 3\n", "world.n-uavs: unknown field"),
    ("[world]\nn_uavs = 2.5\n", "world.n_uavs: expected int, got float 2.5"),
    ("[world]\nn_uavs = true\n", "world.n_uavs: expected int, got bool True"),
    ("[learning]\ngamma = -0.1\n", "learning.gamma: expected float >= 0.0, got -0.1"),
    ("[world]\nstep_s = 0\n", "world.step_s: expected float > 0.0, got 0"),
    ("[run]\nclock = \"fast\"\n", r"run.clock: not an allowed value, got 'fast' \(expected one of lockstep, async\)"),
    ("[world]\ntarget_values = [3, \"x\"]\n", r"world.target_values\[1\]: expected float, got str 'x'"),
    ("[word]\n", r"unknown section \[word\]"),
    ("[world\n", "not valid TOML"),
    ("[world]\nn_uavs = 2\nuav_values = [1, 1, 1]\n", "world.uav_values: has 3 entries"),
])
def test_broken_scenarios_name_file_and_field(tmp_path, text, message):
    path = tmp_path / "broken.toml"
    path.write_text(text)
    with pytest.raises(ScenarioError, match=message) as info:
        load_scenario(str(path))
    assert str(path) in str(info.value)


def test_missing_file_and_unknown_builtin():
    with pytest.raises(ScenarioError, match="not found"):
        load_scenario("/nonexistent/x.toml")
    with pytest.raises(ScenarioError, match="no such built-in"):
        load_scenario("nosuchscenario")


def test_resolved_toml_loads_back_to_the_same_scenario(paper, tmp_path):
    s = paper.replace(**{"world.flee_distance": 0.123456789, "run.clock": "lockstep"})
    path = tmp_path / "resolved.toml"
    path.write_text(s.resolved_toml())
    back = load_scenario(str(path))
    assert (back.world, back.model, back.learning, back.run) == (s.world, s.model, s.learning, s.run)


def test_the_fingerprint_covers_the_calibration_file_contents(tmp_path, paper):
    import shutil

    from common.config import load_scenario, scenario_differences
    (tmp_path / "mine.toml").write_text(paper.resolved_toml())
    shutil.copy(paper.calibration_path(), tmp_path / paper.model.calibration_file)
    same = load_scenario(str(tmp_path / "mine.toml"))
    assert same.fingerprint == paper.fingerprint            # where it comes from does not matter, what it says does
    path = tmp_path / paper.model.calibration_file
    path.write_text(path.read_text().replace("0.", "0.01", 1))
    changed = load_scenario(str(tmp_path / "mine.toml"))
    assert changed.fingerprint != paper.fingerprint
    (diff,) = scenario_differences(changed, paper.canonical_toml(), "the world")
    assert diff.startswith("calibration.file_sha256 ")
