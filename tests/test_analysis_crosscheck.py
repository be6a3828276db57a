"""Issue 4: analysis predictions against co-simulation, and the analyze command end to end."""

import json

import pytest

from wpl_mbd.analysis.crosscheck import crosscheck
from wpl_mbd.cli import main
from wpl_mbd.config import models_dir


@pytest.fixture(scope="module")
def checked(paper_sim):
    return crosscheck(paper_sim)


def test_measured_contraction_is_within_2_percent_of_the_prediction(checked):
    c = checked["contraction"]
    assert c["predicted"] == pytest.approx(1 - 0.015 * 10)
    assert len(c["measured"]) == 5
    assert c["max_relative_difference"] < 0.02


def test_divergence_is_observed_just_outside_the_region(checked):
    d = checked["divergence"]
    assert d["lambda_Kh"] > 2 and d["predicted_growth"] == pytest.approx(1.05)
    assert d["diverges"] and d["max_relative_difference"] < 0.02
    assert d["error_norm_m"] == sorted(d["error_norm_m"])


def test_noise_floor_matches_the_closed_form(checked):
    n = checked["noise_floor"]
    # sqrt(lambda sigma^2 / (K (2 - lambda K))) = sqrt(0.015 * 0.01 / (10 * 1.85)) m
    assert n["predicted_std_m"] == pytest.approx((0.015 * 0.01 / 18.5) ** 0.5)
    # ~15000 samples, AR(1) with rho = 0.85 across iterations: the std is known to a few per cent
    assert n["relative_difference"] < 0.05


def test_without_stiffness_along_x_the_waypoints_random_walk(checked):
    w = checked["x_random_walk"]
    assert w["predicted_std_m"] == pytest.approx(40**0.5 * 0.015 * 0.1)
    assert w["relative_difference"] < 0.1  # ~300 samples: std known to ~4 %


def test_analyze_writes_the_report_and_json(tmp_path, capsys):
    assert main(["analyze", str(models_dir() / "paper-sim.toml"), "--out", str(tmp_path)]) == 0
    data = json.loads((tmp_path / "analysis.json").read_text())
    assert data["lambda_Kh"] == pytest.approx(0.15) and data["converges"] is True
    assert data["contraction_per_iteration"] == pytest.approx(0.85)
    assert data["lambda_range"] == pytest.approx([0.0, 0.2])
    for key in ("gain_margin_dB", "phase_margin_deg", "delay_margin_s"):
        assert key in data
    assert data["robust"]["lambda_range"] == pytest.approx([0.0, 0.1])  # K_h in [5, 20]: lambda < 2 / 20
    assert (tmp_path / "report.md").stat().st_size > 0
    assert "ILC converges" in capsys.readouterr().out


def test_a_divergent_parameter_set_is_reported_loudly(tmp_path, capsys, paper_sim):
    text = (
        (models_dir() / "paper-sim.toml")
        .read_text()
        .replace("learning_rate_m_per_N = 0.015 # lambda (Table I)", "learning_rate_m_per_N = 0.25  # lambda K_h = 2.5")
    )
    bad = tmp_path / "divergent.toml"
    bad.write_text(text)
    assert main(["analyze", str(bad), "--out", str(tmp_path / "a")]) == 1
    assert "DOES NOT CONVERGE" in (tmp_path / "a" / "report.md").read_text()
    assert "ILC DOES NOT CONVERGE: rho(I - lambda K_h) = 1.5 >= 1" in capsys.readouterr().err
    main(
        [
            "simulate",
            str(bad),
            "--method",
            "proposed",
            "--iterations",
            "2",
            "--out",
            str(tmp_path / "s"),
            "--no-progress",
        ]
    )
    assert "WARNING (proposed): ILC DOES NOT CONVERGE" in capsys.readouterr().err


def test_co_simulated_force_step_poles_agree_with_the_predicted_ones():
    # the DART Sawyer and the msd human FMU of the system file, a 5 N force step (1.5 s co-simulated)
    from pathlib import Path

    from wpl_mbd.analysis import crosscheck_system as cs
    from wpl_mbd.analysis.from_system_file import system_analysis_params

    f = Path(__file__).resolve().parents[1] / "models" / "systems" / "paper-experiment.toml"
    params, _, extra = system_analysis_params(f)
    r = cs.check_poles(f, params, extra, 0.05)
    wn, zeta = r["rows"]
    assert wn["agree"] and zeta["agree"]
    assert 5.0 < wn["measured"] < 50.0 and 0.1 < zeta["measured"] < 1.0


def test_co_simulation_is_stable_below_and_unstable_above_the_sampled_data_critical_sensor_delay():
    # tracking mode cancelling the F/T reading, a 20 kN/m spring human at the path's zero-slope point
    # (x = 0.14 m): DART Sawyer + spring_human + ft_sensor FMUs, 1.5 s runs
    from pathlib import Path

    import numpy as np

    from wpl_mbd.analysis import crosscheck_system as cs
    from wpl_mbd.analysis import margins as mg
    from wpl_mbd.analysis import sampled_data as sd
    from wpl_mbd.components.dart_sawyer import DartSawyer

    f = Path(__file__).resolve().parents[1] / "models" / "systems" / "paper-experiment.toml"
    start = [0.14, 0.68, 0.0]
    probe = DartSawyer(
        "probe",
        mode="tracking",
        stiffness_xy_N_per_m=500.0,
        damping_xy_N_s_per_m=60.0,
        start_x_m=start[0],
        start_y_m=start[1],
        start_z_m=start[2],
    )
    Hy = 1.0 / np.linalg.inv(probe.model.task_mass_matrix(probe.q_start))[1, 1]
    loop = sd.SampledLoop(
        mg.RobotImpedance(Hy, 500.0, 60.0),
        mg.HumanArm(0.0, 0.0, 20000.0),
        "tracking",
        0.001,
        100.0,
        0.0,
        exchange="cosim",
    )
    crit = sd.critical_sensor_delay_fine_s(loop, 0.1)
    assert 0.01 < crit < 0.02
    for delay, unstable in ((crit - 0.002, False), (crit + 0.002, True)):
        rec = cs._bench_run(
            f,
            {"mode": "tracking"},
            "spring_human",
            {"stiffness_N_per_m": 20000.0, "target_mode": 0},
            [0.0, 2.0, 0.0],
            1.5,
            {"delay_s": delay, "noise_sigma_N": 0.0},
            track=True,
            start_m=start,
        )
        assert cs._grows(rec, 1, 1.5) == unstable
