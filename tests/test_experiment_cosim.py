"""Issue 3, whole-system tier: the co-simulated experiment (DART Sawyer, human and sensor FMUs)."""

import json
from pathlib import Path

import numpy as np
import pytest

from wpl_mbd.cli import main
from wpl_mbd.config import models_dir

SYSTEMS = models_dir() / "systems"


def simulate(tmp_path_factory, system: str) -> Path:
    out = tmp_path_factory.mktemp(system)
    assert (
        main(["simulate", str(SYSTEMS / f"{system}.toml"), "--iterations", "2", "--out", str(out), "--no-progress"])
        == 0
    )
    return out


@pytest.fixture(scope="module")
def proposed(tmp_path_factory):
    return simulate(tmp_path_factory, "paper-experiment")


@pytest.fixture(scope="module")
def impedance(tmp_path_factory):
    return simulate(tmp_path_factory, "paper-experiment-impedance")


def rows(out):
    return next(iter(json.loads((out / "metrics.json").read_text())["methods"].values()))["iterations"]


def test_proposed_learns_the_path_in_the_co_simulated_experiment(proposed):
    first, second = rows(proposed)
    assert second["mean_path_error_m"] < 0.015  # Fig. 9a: within 0.015 m after (at most) 3 iterations
    assert second["mean_force_N"] < 0.25 * first["mean_force_N"]
    # the measured force comes down towards the sensor's noise: |n| of N(0, 0.1^2 I) averages 0.16 N
    assert second["mean_force_N"] < 1.0
    for name in ("fig7a-paths.png", "fig8a-force.png", "fig9-per-iteration.png", "table2-periods.md"):
        assert (proposed / name).stat().st_size > 0


def test_the_robot_stays_in_the_plane_and_the_record_has_every_component(proposed):
    import csv

    with (proposed / "timeseries-proposed.csv").open() as fh:
        header = next(csv.reader(fh))
    data = np.loadtxt(proposed / "timeseries-proposed.csv", delimiter=",", skiprows=1)
    col = {name: i for i, name in enumerate(header)}
    assert {"robot.q_right_j0_rad", "human.force_y_N", "sensor.measured_force_y_N", "controller.iteration"} <= set(col)
    assert np.abs(data[:, col["robot.pos_z_m"]]).max() < 1e-3  # horizontal plane z = 0 (stiff z)


def test_impedance_only_does_not_learn(impedance):
    first, second = rows(impedance)
    assert second["mean_force_N"] > 0.9 * first["mean_force_N"]  # the force does not decrease
    assert first["force_function"] > 0 and second["force_function"] > 0  # never below f_tau everywhere
    assert second["mean_path_error_m"] == pytest.approx(first["mean_path_error_m"], rel=0.1)
    for name in ("fig7b-paths.png", "fig8b-force.png"):  # the paper's panels (b): impedance control
        assert (impedance / name).stat().st_size > 0
