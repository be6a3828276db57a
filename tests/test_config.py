"""Scenario files: every parameter explicit, bad input named by file, key, value and range."""

from pathlib import Path

import pytest

from wpl_mbd.config import load_scenario, models_dir
from wpl_mbd.errors import ConfigError

SIM = models_dir() / "paper-sim.toml"


def write_variant(tmp_path: Path, old: str, new: str) -> Path:
    text = SIM.read_text()
    assert old in text
    path = tmp_path / "bad.toml"
    path.write_text(text.replace(old, new, 1))
    return path


def test_paper_scenarios_load_with_the_papers_values():
    sim = load_scenario("paper-sim")
    assert sim.waypoints.count == 31 and sim.learning.threshold_N == 1.0 and sim.adam.alpha_m == 0.01
    assert sim.ilc.learning_rate_m_per_N == 0.015 and sim.human.stiffness_N_per_m == 10.0
    assert sim.learning.replan_radius_m == 0.002 and sim.adam.beta2 == 0.999 and sim.adam.epsilon == 1e-8
    exp = load_scenario(models_dir() / "paper-experiment.toml")
    assert exp.waypoints.count == 41 and exp.learning.threshold_N == 2.0
    assert exp.adam.alpha_m == 0.015 and exp.ilc.learning_rate_m_per_N == 0.005
    w0 = exp.initial_waypoints()
    assert w0[1].tolist() == pytest.approx([0.014, 0.5, 0.0])  # W_0 of Section V
    path = exp.path.geometry()
    assert path.y(0.14) == pytest.approx(0.18 + 0.5)  # y_d = 0.18 sin(pi x / 0.28) + 0.5


def test_sim_path_is_the_papers_w_tar_with_0_02_i():
    path = load_scenario("paper-sim").path.geometry()
    for i in range(31):
        x = -0.7 + 0.02 * i
        assert path.y(x) == pytest.approx(
            0.2 * __import__("math").sin(10 / 3 * __import__("math").pi * (-0.3 + 0.02 * i)) + 0.44
        )


def test_out_of_range_value_names_file_key_value_and_range(tmp_path):
    path = write_variant(tmp_path, "beta1 = 0.9", "beta1 = 1.5")
    with pytest.raises(ConfigError) as info:
        load_scenario(path)
    assert str(info.value) == f"{path}: adam.beta1 = 1.5: Input should be less than 1"
    assert info.value.key == "adam.beta1" and info.value.value == 1.5


def test_unknown_key_lists_the_allowed_keys(tmp_path):
    path = write_variant(tmp_path, "alpha_m = 0.01", "alpha_m = 0.01\nalpha = 0.01")
    with pytest.raises(ConfigError) as info:
        load_scenario(path)
    assert info.value.key == "adam.alpha"
    assert "unknown key; allowed keys here: ['alpha_m', 'beta1', 'beta2', 'carry', 'epsilon'" in str(info.value)


def test_missing_key_is_named(tmp_path):
    path = write_variant(tmp_path, "replan_radius_m = 0.002       # R (Table I)\n", "")
    with pytest.raises(ConfigError) as info:
        load_scenario(path)
    assert (
        str(info.value)
        == f"{path}: learning.replan_radius_m: missing: this key is required (every parameter is explicit)"
    )


def test_bad_choice_names_the_allowed_values(tmp_path):
    path = write_variant(tmp_path, 'target = "same_x"', 'target = "closest"')
    with pytest.raises(ConfigError) as info:
        load_scenario(path)
    assert str(info.value) == f"{path}: human.target = 'closest': Input should be 'same_x' or 'nearest'"


def test_cross_field_check_names_the_section(tmp_path):
    path = write_variant(tmp_path, "x_end_m = -0.1", "x_end_m = -0.9")
    with pytest.raises(ConfigError) as info:
        load_scenario(path)
    assert info.value.key == "path"
    assert "x_end_m = -0.9 must be greater than x_start_m = -0.7" in str(info.value)


def test_wrong_type_and_bad_syntax(tmp_path):
    path = write_variant(tmp_path, "count = 31", 'count = "many"')
    with pytest.raises(
        ConfigError,
        match=r"waypoints.count = 'many': must be an integer \(e.g. 8\), not a TOML string; strings, booleans and floats are not converted",
    ):
        load_scenario(path)
    path.write_text("[scenario\nname = 1")
    with pytest.raises(ConfigError, match=r"bad.toml: not valid TOML: .*line 1"):
        load_scenario(path)


def test_unknown_scenario_name_lists_known_ones():
    with pytest.raises(
        ConfigError,
        match=r"no such scenario file; scenarios in models/: \[.*'paper-experiment', 'paper-experiment-leader', 'paper-sim'",
    ):
        load_scenario("paper-simulation")
