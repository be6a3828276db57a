"""The spring_human FMU and its Python twin: one set of parameters (names, defaults, ranges), built by
the same registry path with the same scenario bindings, and equal forces to rounding (Eq. 4)."""

import numpy as np
import pytest

from wpl_mbd.assembly import registry, scenario_bindings
from wpl_mbd.config import load_scenario, models_dir
from wpl_mbd.errors import ConfigError


def test_the_twins_declare_the_same_parameters():
    py = registry.describe("python", "spring_human").parameters
    fmu = registry.describe("fmu", "spring_human").parameters
    assert sorted((p.name, p.unit, float(p.start), p.min, p.max) for p in py) == sorted(
        (p.name, p.unit, float(p.start), p.min, p.max) for p in fmu
    )
    assert {p.name for p in py} >= {"stiffness_N_per_m", "target_mode", "path_amplitude_m", "plane_z_m"}


@pytest.mark.parametrize("scenario_name", ["paper-sim", "paper-experiment"])
@pytest.mark.parametrize("mode", [0, 1])
def test_fmu_and_python_spring_humans_agree(scenario_name, mode):
    scenario = load_scenario(scenario_name)
    ctx = registry.BuildContext("<test>", models_dir(), scenario)
    given = {"stiffness_N_per_m": 37.0, "target_mode": mode}
    fmu = registry.build_component("h", "fmu", "spring_human", given, scenario_bindings(scenario), ctx)
    py = registry.build_component("h", "python", "spring_human", given, scenario_bindings(scenario), ctx)
    path = scenario.path.geometry()
    assert py.path == path and py.k == 37.0  # the scenario's path, bound by name
    fmu.initialize(0.0)
    rng = np.random.default_rng(3)
    lo, hi = path.x_start_m - 0.05, path.x_end_m + 0.05
    t = 0.0
    for pos in np.column_stack([rng.uniform(lo, hi, 50), rng.uniform(0.1, 0.8, 50), rng.uniform(-0.02, 0.02, 50)]):
        inputs = {"pos_x_m": pos[0], "pos_y_m": pos[1], "pos_z_m": pos[2]}
        fmu.set_inputs(inputs)
        py.set_inputs(inputs)
        got, want = fmu.get_outputs(), py.get_outputs()
        target = path.same_x_point(pos) if mode == 0 else path.nearest_point(pos)
        for i, axis in enumerate("xyz"):
            assert want[f"force_{axis}_N"] == pytest.approx(37.0 * (target[i] - pos[i]), abs=1e-12)  # Eq. 4
            assert got[f"force_{axis}_N"] == pytest.approx(want[f"force_{axis}_N"], abs=1e-9)
        fmu.do_step(t, 0.001)
        t += 0.001
    fmu.terminate()


@pytest.mark.parametrize("kind", ["python", "fmu"])
@pytest.mark.parametrize(
    "given, key, allowed",
    [
        ({"stiffness_N_per_m": -1.0}, "stiffness_N_per_m", "must be a number in [0, inf] N/m"),
        ({"target_mode": 2}, "target_mode", "must be an integer in [0, 1] (the declared range"),
    ],
)
def test_out_of_range_parameters_are_rejected_when_the_system_is_built(kind, given, key, allowed):
    scenario = load_scenario("paper-sim")
    ctx = registry.BuildContext("sys.toml", models_dir(), scenario)
    with pytest.raises(ConfigError) as err:
        registry.build_component("human", kind, "spring_human", given, scenario_bindings(scenario), ctx)
    assert err.value.file == "sys.toml" and err.value.key == f"components.human.parameters.{key}"
    assert err.value.allowed.startswith(allowed)


def test_the_old_target_spelling_says_what_to_write():
    ctx = registry.BuildContext("sys.toml", models_dir())
    with pytest.raises(ConfigError) as err:
        registry.build_component("human", "python", "spring_human", {"target": "same_x"}, {}, ctx)
    assert str(err.value).startswith(
        "sys.toml: components.human.parameters.target = 'same_x': renamed to target_mode (0 = same_x, 1 = nearest)"
    )
