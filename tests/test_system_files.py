"""System files: slot fillers by kind, validation errors naming file and connection, any FMU in a slot."""

import math

import numpy as np
import pytest
from test_fmu_component import lag_fmu  # noqa: F401  (fixture: a small third-party-style FMU)

from wpl_mbd.assembly import load_system, registry, run_method
from wpl_mbd.config import models_dir
from wpl_mbd.errors import ConfigError, ConnectionError_
from wpl_mbd.evaluation.metrics import iteration_metrics

PYTHON_SYSTEM = (models_dir() / "systems" / "paper-sim-python.toml").read_text()
SCENARIO = (models_dir() / "paper-sim.toml").as_posix()


def write(tmp_path, text, name="sys.toml"):
    path = tmp_path / name
    path.write_text(text.replace('scenario = "../paper-sim.toml"', f'scenario = "{SCENARIO}"'))
    return path


def test_python_system_file_gives_the_same_numbers_as_the_scenario_run():
    built = load_system(models_dir() / "systems" / "paper-sim-python.toml", iterations=3)
    run = built.run()
    direct = run_method(built.scenario, "proposed")
    path = built.scenario.path.geometry()
    assert iteration_metrics(run, path) == iteration_metrics(direct, path)


@pytest.mark.parametrize(
    "old,new,message",
    [
        (
            'from = "robot.pos_{axis}_m"\nto = "human.pos_{axis}_m"',
            'from = "robt.pos_{axis}_m"\nto = "human.pos_{axis}_m"',
            "connection robt.pos_x_m -> human.pos_x_m: unknown component 'robt'; components are ['controller', 'human', 'robot']",
        ),
        (
            'from = "robot.pos_{axis}_m"\nto = "human.pos_{axis}_m"',
            'from = "robot.position_{axis}_m"\nto = "human.pos_{axis}_m"',
            "connection robot.position_x_m -> human.pos_x_m: 'robot.position_x_m' is not a port of 'robot'; a connection "
            "starts at an output: ['pos_x_m', 'pos_y_m', 'pos_z_m', 'vel_x_m_per_s', 'vel_y_m_per_s', 'vel_z_m_per_s']",
        ),
        (
            'from = "robot.pos_{axis}_m"\nto = "human.pos_{axis}_m"',
            'from = "robot.ref_pos_{axis}_m"\nto = "human.pos_{axis}_m"',
            "connection robot.ref_pos_x_m -> human.pos_x_m: 'robot.ref_pos_x_m' is an input of 'robot'; a connection "
            "starts at an output: ['pos_x_m', 'pos_y_m', 'pos_z_m', 'vel_x_m_per_s', 'vel_y_m_per_s', 'vel_z_m_per_s']",
        ),
        (
            'from = "human.force_{axis}_N"\nto = "controller.force_{axis}_N"',
            'from = "human.force_{axis}_N"\nto = "controller.pos_{axis}_m"',
            "connection human.force_x_N -> controller.pos_x_m: unit mismatch: 'human.force_x_N' is in 'N', "
            "'controller.pos_x_m' in 'm'",
        ),
    ],
)
def test_bad_connections_are_rejected_naming_file_and_connection(tmp_path, old, new, message):
    assert old in PYTHON_SYSTEM
    path = write(tmp_path, PYTHON_SYSTEM.replace(old, new))
    with pytest.raises(ConnectionError_) as info:
        load_system(path)
    assert str(info.value) == f"{path}: {message}"


def test_unconnected_required_input_is_named(tmp_path):
    text = PYTHON_SYSTEM.replace(
        '[[connections]]\nfrom = "controller.ref_pos_{axis}_m"\nto = "robot.ref_pos_{axis}_m"\n', ""
    )
    path = write(tmp_path, text)
    with pytest.raises(ConnectionError_) as info:
        load_system(path)
    assert str(info.value) == f"{path}: required input 'robot.ref_pos_x_m' (m) is not connected"


def test_unknown_kind_model_and_parameter_are_config_errors(tmp_path):
    path = write(tmp_path, PYTHON_SYSTEM.replace('model = "ideal_robot"', 'model = "perfect_robot"'))
    with pytest.raises(ConfigError) as info:
        load_system(path)
    known = registry.models("python")
    assert {"controller", "ideal_robot", "spring_human"} <= set(known)
    assert str(info.value) == f"{path}: components.robot.model = 'perfect_robot': python models are {known}"
    path = write(tmp_path, PYTHON_SYSTEM.replace("stiffness_N_per_m = 10.0", "stiffnes_N_per_m = 10.0"))
    with pytest.raises(
        ConfigError,
        match=r"components.human.parameters.stiffnes_N_per_m = 10.0: not a parameter of "
        r"python model 'spring_human'; parameters: \['stiffness_N_per_m', 'target_mode'",
    ):
        load_system(path)
    path = write(
        tmp_path,
        PYTHON_SYSTEM.replace('kind = "python"\nmodel = "ideal_robot"', 'kind = "robot"\nmodel = "ideal_robot"'),
    )
    with pytest.raises(
        ConfigError, match=r"components.robot.kind = 'robot': Input should be 'python', 'fmu', 'dart' or 'hil'"
    ):
        load_system(path)
    path = write(
        tmp_path, PYTHON_SYSTEM.replace('scenario = "../paper-sim.toml"', 'scenario = "nowhere.toml"'), "s2.toml"
    )
    with pytest.raises(ConfigError, match=r"system.scenario = 'nowhere.toml': no such scenario file"):
        load_system(path)


def lag_system(lag, connections, extra=""):
    return f"""
[system]
name = "lags"
description = "two first-order lags from a test FMU"
step_s = 0.01
stop_time_s = 1.0

[components.a]
kind = "fmu"
model = "{lag.as_posix()}"
parameters = {{ T = 0.5, y0 = 1.0 }}

[components.b]
kind = "fmu"
model = "{lag.as_posix()}"
parameters = {{ T = 0.2 }}
{extra}
{connections}
"""


def test_an_fmu_that_is_not_ours_runs_in_a_system(tmp_path, lag_fmu):  # noqa: F811
    path = tmp_path / "lags.toml"
    path.write_text(lag_system(lag_fmu, '[[connections]]\nfrom = "a.y"\nto = "b.u"\n'))
    run = load_system(path).run()
    assert run.error is None and len(run.recorder) == 101
    a, b = run.recorder["a.y"], run.recorder["b.y"]
    # exact discretisation of y' = (u - y) / T with u held over each step (Gauss-Seidel: b sees a at t_k)
    h = 0.01
    ea, eb = math.exp(-h / 0.5), math.exp(-h / 0.2)
    want_a, want_b = [1.0], [0.0]
    for _ in range(100):
        want_a.append(ea * want_a[-1])
        want_b.append(eb * want_b[-1] + (1 - eb) * want_a[-2])
    assert np.allclose(a, want_a, atol=1e-12) and np.allclose(b, want_b, atol=1e-12)


def test_algebraic_loop_through_fmu_feedthrough_is_reported_and_broken_where_the_file_says(tmp_path, lag_fmu):  # noqa: F811
    loop = '[[connections]]\nfrom = "a.w"\nto = "b.u"\n\n[[connections]]\nfrom = "b.w"\nto = "a.u"\n'
    path = tmp_path / "loop.toml"
    path.write_text(lag_system(lag_fmu, loop))
    with pytest.raises(ConnectionError_) as info:
        load_system(path)
    assert str(info.value) == (
        f"{path}: algebraic loop: a.w -> b.w -> a.w; break it by marking one connection in "
        "the loop `delayed = true` in the system file"
    )
    path.write_text(lag_system(lag_fmu, loop.replace('to = "a.u"\n', 'to = "a.u"\ndelayed = true\n')))
    assert load_system(path).run().error is None


def test_fmu_parameter_that_does_not_exist_is_named(tmp_path, lag_fmu):  # noqa: F811
    path = tmp_path / "lags.toml"
    path.write_text(lag_system(lag_fmu, '[[connections]]\nfrom = "a.y"\nto = "b.u"\n').replace("T = 0.2", "TT = 0.2"))
    with pytest.raises(ConfigError) as info:
        load_system(path)
    assert str(info.value) == (
        f"{path}: components.b.parameters.TT = 0.2: not a parameter of FMU 'lag'; parameters: ['T', 'y0', 't_end']; "
        "did you mean T?"
    )


def test_a_bad_dart_parameter_is_named_with_the_system_file_and_key(tmp_path):
    text = (models_dir() / "systems" / "paper-experiment.toml").read_text()
    text = text.replace('mode = "compliant"', 'mode = "complaint"').replace(
        'scenario = "../paper-experiment.toml"', f'scenario = "{(models_dir() / "paper-experiment.toml").as_posix()}"'
    )
    path = tmp_path / "bad-robot.toml"
    path.write_text(text)
    with pytest.raises(ConfigError) as info:
        load_system(path)
    assert str(info.value) == (
        f"{path}: components.robot.parameters.mode = 'complaint': must be one of tracking, compliant"
    )


def test_parameter_overrides_replace_component_parameters(tmp_path):
    path = models_dir() / "systems" / "paper-sim-python.toml"
    built = load_system(path, overrides={"human.stiffness_N_per_m": 25.0})
    assert built.system.components["human"].k == 25.0
    with pytest.raises(ConfigError, match=r"humn.stiffness_N_per_m = 25.0: must be 'component.parameter'"):
        load_system(path, overrides={"humn.stiffness_N_per_m": 25.0})


# ----------------------------------------------------------------------------- the model registry

from wpl_mbd.components.protocol import Component, ComponentDescription, Port  # noqa: E402


class _Gain(Component):
    """A test model following the constructor contract: force = gain * pos (per axis)."""

    description = ComponentDescription(
        kind="gain",
        inputs=tuple(Port(f"pos_{a}_m", "m") for a in "xyz"),
        outputs=tuple(Port(f"force_{a}_N", "N") for a in "xyz"),
        parameters=(Port("gain_N_per_m", "N/m", "gain", 2.0, min=0.0, max=100.0), Port("path_offset_m", "m", "", 0.0)),
        feedthrough=frozenset((f"pos_{a}_m", f"force_{a}_N") for a in "xyz"),
    )

    def __init__(self, name, **parameters):
        super().__init__(name)
        self.parameters = parameters
        self._out = {}

    def initialize(self, t0):
        pass

    def set_inputs(self, values):
        self._out = {f"force_{k[4]}_N": self.parameters["gain_N_per_m"] * v for k, v in values.items()}

    def get_outputs(self):
        return dict(self._out)

    def do_step(self, t, h):
        pass


@pytest.fixture
def gain_model():
    registry.register("python", "test_gain", _Gain)
    registry.register_factory("hil", "test_bench", _Gain.description, lambda name, p, ctx: _Gain(name, **p))
    yield
    registry._entries.pop(("python", "test_gain"), None)
    registry._entries.pop(("hil", "test_bench"), None)


@pytest.mark.parametrize("kind, model", [("python", "test_gain"), ("hil", "test_bench")])
def test_a_registered_model_fills_a_slot_checked_bound_and_defaulted(tmp_path, gain_model, kind, model):
    assert model in registry.models(kind)
    text = PYTHON_SYSTEM.replace(
        'kind = "python"\nmodel = "spring_human"\nparameters = { stiffness_N_per_m = 10.0, target_mode = 0 }',
        f'kind = "{kind}"\nmodel = "{model}"',
    )
    assert text != PYTHON_SYSTEM
    built = load_system(write(tmp_path, text))
    human = built.system.components["human"]
    # the default of the description, and the scenario's path offset bound by name (paper-sim: 0.44 m)
    assert human.parameters == {"gain_N_per_m": 2.0, "path_offset_m": 0.44}
    built = load_system(write(tmp_path, text), overrides={"human.gain_N_per_m": 5.0})
    assert built.system.components["human"].parameters["gain_N_per_m"] == 5.0
    with pytest.raises(ConfigError) as err:
        load_system(write(tmp_path, text), overrides={"human.gain_N_per_m": 500.0})
    assert err.value.key == "components.human.parameters.gain_N_per_m"
    assert err.value.allowed.startswith("must be a number in [0, 100] N/m")


def test_a_kind_without_models_is_named(tmp_path):
    text = PYTHON_SYSTEM.replace('kind = "python"\nmodel = "ideal_robot"', 'kind = "hil"\nmodel = "sawyer_bench"')
    path = write(tmp_path, text)
    with pytest.raises(ConfigError) as err:
        load_system(path)
    assert err.value.key == "components.robot.model" and err.value.value == "sawyer_bench"
    assert "hil models" in err.value.allowed


def test_an_fmu_parameter_out_of_its_declared_range_stops_before_any_output(tmp_path):
    from wpl_mbd.cli import main

    text = (
        (models_dir() / "systems" / "paper-experiment-spring.toml")
        .read_text()
        .replace("stiffness_N_per_m = 200.0", "stiffness_N_per_m = -5.0")
        .replace(
            'scenario = "../paper-experiment.toml"',
            f'scenario = "{(models_dir() / "paper-experiment.toml").as_posix()}"',
        )
    )
    path = tmp_path / "bad.toml"
    path.write_text(text)
    out = tmp_path / "results"
    assert main(["simulate", str(path), "--out", str(out), "--no-progress"]) == 2
    assert not out.exists()


def test_a_value_the_fmu_itself_refuses_fails_before_any_work(tmp_path, capsys):
    """sample_rate_Hz = 0 has no declared min (the FT sensor FMU checks > 0 itself): the build
    initialises a throw-away instance, so the run is refused with exit 2 and no output folder."""
    from wpl_mbd.cli import main

    text = (models_dir() / "systems" / "human-sensor-fmu.toml").read_text()
    assert "sample_rate_Hz" not in text
    text = text.replace("delay_s = 0.005 }", "delay_s = 0.005, sample_rate_Hz = 0.0 }", 1)
    path = write(tmp_path, text)
    out = tmp_path / "out"
    assert main(["simulate", str(path), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert err == (
        f"error: {path}: components.sensor.parameters: the FMU refused its parameters or start values "
        "when initialised with them, before any work: component 'sensor' at t = 0 s: "
        "fmi2ExitInitializationMode returned fmi2Error (instance 'sensor-preflight'); "
        "FMU log: sample_rate_Hz = 0 must be > 0"
    )
    assert not out.exists()
