"""Strict input (issue 11, items 5-6): no coercion, finite values, file kinds by content, budgets, bad files in one line."""

import math
import os
import re
import shutil
import zipfile
from pathlib import Path

import fmpy
import pytest
from conftest import build_test_fmu
from fmpy.validation import validate_fmu
from test_fmu_component import LAG_C, LAG_XML

from wpl_mbd.assembly import load_system
from wpl_mbd.assembly.budget import DEFAULT_MAX_STEPS, check_budget, scenario_budget, system_budget
from wpl_mbd.cli import main
from wpl_mbd.components.fmu import FmuComponent
from wpl_mbd.components.fmu_check import check_fmu_file
from wpl_mbd.components.urdf_check import check_urdf
from wpl_mbd.config import load_scenario, models_dir
from wpl_mbd.config.system_file import load_system_file
from wpl_mbd.errors import BuildError, ComponentError, ConfigError
from wpl_mbd.fmu_build import compile_shared_library, find_compiler, fmi_include_dir

SIM = (models_dir() / "paper-sim.toml").read_text()
PYSYS = (
    (models_dir() / "systems" / "paper-sim-python.toml")
    .read_text()
    .replace('"../paper-sim.toml"', f'"{(models_dir() / "paper-sim.toml").as_posix()}"')
)
EXP = (
    (models_dir() / "systems" / "paper-experiment.toml")
    .read_text()
    .replace('"../paper-experiment.toml"', f'"{(models_dir() / "paper-experiment.toml").as_posix()}"')
)
URDF = (models_dir() / "sawyer.urdf").read_text()


def variant(tmp_path, base, old, new, name="bad.toml"):
    assert old in base, old
    path = tmp_path / name
    path.write_text(base.replace(old, new, 1))
    return path


# ------------------------------------------------------------------ scenario files: typed as written, finite

NUMBER = "must be a number (e.g. 0.01 or 200), not a TOML {}; strings and booleans are not converted"
INTEGER = "must be an integer (e.g. 8), not a TOML {}; strings, booleans and floats are not converted"
FINITE = "must be a finite number (inf and nan are not allowed here)"


@pytest.mark.parametrize(
    "old,new,key,value,message",
    [
        ("step_s = 0.04", 'step_s = "0.04"', "simulation.step_s", "'0.04'", NUMBER.format("string")),
        ("count = 31", 'count = "8"', "waypoints.count", "'8'", INTEGER.format("string")),
        ("count = 31", "count = 31.0", "waypoints.count", "31.0", INTEGER.format("float")),
        ("iterations = 8", "iterations = true", "scenario.iterations", "True", INTEGER.format("boolean")),
        (
            "reset_each_iteration = false",
            'reset_each_iteration = "no"',
            "adam.reset_each_iteration",
            "'no'",
            "must be true or false, not a TOML string; strings and numbers are not converted",
        ),
        (
            "stiffness_N_per_m = 10.0 ",
            "stiffness_N_per_m = true ",
            "human.stiffness_N_per_m",
            "True",
            NUMBER.format("boolean"),
        ),
        ("speed_m_per_s = 0.05", "speed_m_per_s = inf", "planner.speed_m_per_s", "inf", FINITE),
        ("threshold_N = 1.0 ", "threshold_N = inf ", "learning.threshold_N", "inf", FINITE),
        ("iteration_timeout_s = 600.0", "iteration_timeout_s = inf", "simulation.iteration_timeout_s", "inf", FINITE),
        ("alpha_m = 0.01", "alpha_m = nan", "adam.alpha_m", "nan", FINITE),
        (
            "start_m = [-0.7, 0.44, 0.0]",
            'start_m = [-0.7, "0.44", 0.0]',
            "waypoints.start_m.1",
            "'0.44'",
            NUMBER.format("string"),
        ),
        (
            "stiffness_interval_N_per_m = [5.0, 20.0]",
            "stiffness_interval_N_per_m = [5.0, -inf]",
            "analysis.stiffness_interval_N_per_m.1",
            "-inf",
            FINITE,
        ),
        (
            'axes = ["x", "y", "z"]',
            'axes = "xyz"',
            "learning.axes",
            "'xyz'",
            "must be an array [...], not a TOML string",
        ),
    ],
)
def test_no_coercion_and_no_inf_nan_in_a_scenario(tmp_path, old, new, key, value, message):
    path = variant(tmp_path, SIM, old, new)
    with pytest.raises(ConfigError) as info:
        load_scenario(path)
    assert str(info.value) == f"{path}: {key} = {value}: {message}"


def test_a_toml_integer_is_a_number(tmp_path):
    s = load_scenario(variant(tmp_path, SIM, "stiffness_N_per_m = 10.0 ", "stiffness_N_per_m = 10 "))
    assert s.human.stiffness_N_per_m == 10.0 and isinstance(s.human.stiffness_N_per_m, float)


def test_degenerate_geometry_is_refused_with_the_figures(tmp_path):
    path = variant(tmp_path, SIM, "end_m = [-0.1, 0.44, 0.0]", "end_m = [-0.7, 0.44, 0.0]")
    with pytest.raises(ConfigError) as info:
        load_scenario(path)
    assert str(info.value) == (
        f"{path}: waypoints: start_m = end_m = [-0.7, 0.44, 0.0]: the straight W_0 needs two distinct end points"
    )
    # 0.6 m of W_0 at 0.1 m spacing: 0, 0.1, ..., 0.6 = 7 path points for 31 waypoints; at most 0.6 / 30 = 0.02 m
    path = variant(tmp_path, SIM, "path_point_spacing_m = 0.002", "path_point_spacing_m = 0.1")
    with pytest.raises(ConfigError) as info:
        load_scenario(path)
    assert str(info.value) == (
        f"{path}: planner.path_point_spacing_m = 0.1 m gives 7 path points over the 0.6 m of "
        "W_0, fewer than waypoints.count = 31; at most 0.02 m"
    )
    # 0.08 s at 0.05 m/s = 4 mm per step, path points 2 mm apart
    path = variant(tmp_path, SIM, "step_s = 0.04", "step_s = 0.08")
    with pytest.raises(
        ConfigError,
        match=r"one step of simulation.step_s = 0.08 s at planner.speed_m_per_s = 0.05 m/s "
        r"moves 0.004 m, more than planner.path_point_spacing_m = 0.002 m",
    ):
        load_scenario(path)


@pytest.mark.parametrize(
    "old,new,message",
    [
        (
            "amplitude_m = 0.2",
            "amplitude_m = 1e300",
            "path.amplitude_m = 1e+300: Input should be less than or equal to 1000",
        ),
        ("alpha_m = 0.01", "alpha_m = 1e300", "adam.alpha_m = 1e+300: Input should be less than or equal to 1000"),
        (
            "start_m = [-0.7, 0.44, 0.0]",
            "start_m = [-0.7, 0.44]",
            "waypoints.start_m = [-0.7, 0.44]: has 2 items; it must have at least 3",
        ),
        # 31 waypoints over 0.6 m are 0.02 m apart; 2 pi / 200 = 0.0314 m < 0.04 m
        (
            "omega_rad_per_m = 10.471975511965976",
            "omega_rad_per_m = 200.0",
            "path.omega_rad_per_m = 200: the path's "
            "wavelength 2 pi / omega = 0.0314159 m is shorter than two waypoint spacings (0.04 m): 31 waypoints cannot follow it",
        ),
    ],
)
def test_huge_values_are_refused_with_their_key(tmp_path, old, new, message):
    path = variant(tmp_path, SIM, old, new)
    with pytest.raises(ConfigError) as info:
        load_scenario(path)
    assert str(info.value) == f"{path}: {message}"


@pytest.mark.parametrize("name", ["../../escaped", "a/b", "a\\\\b", ".hidden", "..", "-x"])
def test_a_name_cannot_leave_results(tmp_path, name):
    path = variant(tmp_path, SIM, 'name = "paper-sim"', f'name = "{name}"')
    with pytest.raises(ConfigError, match=r"scenario.name = .*: must be a plain name .*no path separator, no '\.\.'"):
        load_scenario(path)


def test_a_plain_name_with_spaces_and_dots_is_fine(tmp_path):
    assert (
        load_scenario(variant(tmp_path, SIM, 'name = "paper-sim"', 'name = "paper sim v1.2"')).scenario.name
        == "paper sim v1.2"
    )


# ------------------------------------------------------------------ files told apart by content


def test_file_kinds_and_unreadable_files(tmp_path):
    empty = tmp_path / "empty.toml"
    empty.write_text("")
    with pytest.raises(ConfigError) as info:
        load_system_file(empty)
    assert str(info.value) == (f"{empty}: is empty; expected a system file ([system], [components.*], [[connections]])")
    typo = variant(tmp_path, PYSYS, "[system]", "[sytem]", "typo.toml")
    with pytest.raises(ConfigError) as info:
        load_system_file(typo)
    assert str(info.value) == (
        f"{typo}: has no [scenario] or [system] table: its top-level keys are ['sytem', "
        "'components', 'connections'] (did you mean [system] for [sytem]?); expected a system "
        "file ([system], [components.*], [[connections]])"
    )
    system = models_dir() / "systems" / "paper-sim-python.toml"
    with pytest.raises(ConfigError) as info:
        load_scenario(system)
    assert str(info.value) == (
        f"{system}: is a system file (it has a [system] table); run a system file with "
        "`wpl-mbd simulate`; expected a scenario file ([scenario], [path], [waypoints], ...)"
    )
    with pytest.raises(ConfigError) as info:
        load_system_file(models_dir() / "paper-sim.toml")
    assert "is a scenario file (it has a [scenario] table); expected a system file" in str(info.value)
    folder = tmp_path / "folder.toml"
    folder.mkdir()
    with pytest.raises(ConfigError) as info:
        load_scenario(folder)
    assert str(info.value) == f"{folder}: is a directory; expected a TOML file"
    latin1 = tmp_path / "latin1.toml"
    latin1.write_bytes(
        b"# line 1\n# caf\xe9\n[scenario]\n"
    )  # "# line 1\n" is bytes 0-8, "# caf" 9-13: 0xe9 at offset 14, line 2
    with pytest.raises(ConfigError) as info:
        load_scenario(latin1)
    assert str(info.value) == f"{latin1}: not UTF-8 text: byte 0xe9 at line 2 (offset 14); save the TOML file as UTF-8"


def test_a_scenario_key_pointing_at_a_system_file(tmp_path):
    target = models_dir() / "systems" / "paper-experiment.toml"
    path = variant(tmp_path, PYSYS, f'"{(models_dir() / "paper-sim.toml").as_posix()}"', f'"{target.as_posix()}"')
    with pytest.raises(ConfigError) as info:
        load_system_file(path)
    assert str(info.value) == (
        f"{path}: system.scenario = '{target.as_posix()}': {target} is a system file (it has a "
        "[system] table); expected a scenario file ([scenario], [path], [waypoints], ...)"
    )


# ------------------------------------------------------------------ system files: parameters, connections, paths

RANGE = "must be a number in [0, inf] N/m (the declared range of python model 'spring_human')"


@pytest.mark.parametrize(
    "new,value,message",
    [
        ("stiffness_N_per_m = true", "True", RANGE),
        ('stiffness_N_per_m = "10"', "'10'", RANGE),
        ("stiffness_N_per_m = -10.0", "-10.0", RANGE),
        ("stiffness_N_per_m = nan", "nan", FINITE),
        ("stiffness_N_per_m = [10.0]", "[10.0]", "must be a number, a boolean or a string, not a TOML array"),
    ],
)
def test_spring_human_parameters_in_a_system_file(tmp_path, new, value, message):
    path = variant(tmp_path, PYSYS, "stiffness_N_per_m = 10.0", new)
    with pytest.raises(ConfigError) as info:
        load_system(path)
    assert str(info.value) == f"{path}: components.human.parameters.stiffness_N_per_m = {value}: {message}"


@pytest.fixture(scope="module")
def lag(tmp_path_factory):
    # bytes of its own (a comment): load_fmu shares one extraction between files of equal content
    return build_test_fmu(tmp_path_factory.mktemp("strict_lag"), "lag", LAG_C, LAG_XML + "<!-- test_strict_input -->\n")


def lag_system(lag, params):
    return (
        f'connections = []\n\n[system]\nname = "lag"\ndescription = ""\nstep_s = 0.01\nstop_time_s = 0.05\n\n'
        f'[components.a]\nkind = "fmu"\nmodel = "{lag.as_posix()}"\nparameters = {{ {params} }}\n'
    )


@pytest.mark.parametrize(
    "params,key,value,message",
    [
        (
            "T = true",
            "T",
            "True",
            "must be a number (e.g. 0.01 or 200), not a TOML boolean; strings and booleans are not converted",
        ),
        (
            'T = "0.5"',
            "T",
            "'0.5'",
            "must be a number (e.g. 0.01 or 200), not a TOML string; strings and booleans are not converted",
        ),
        ("T = inf", "T", "inf", FINITE),
        ("y0 = -nan", "y0", "nan", FINITE),
    ],
)
def test_fmu_parameters_are_typed_by_the_model_description(tmp_path, lag, params, key, value, message):
    path = tmp_path / "lag.toml"
    path.write_text(lag_system(lag, params))
    with pytest.raises(ConfigError) as info:
        load_system(path)
    assert str(info.value) == f"{path}: components.a.parameters.{key} = {value}: {message}"


def test_a_toml_integer_for_a_real_fmu_parameter_runs(tmp_path, lag):
    path = tmp_path / "lag.toml"
    path.write_text(lag_system(lag, "T = 1, y0 = 2"))
    run = load_system(path).run()
    assert run.error is None
    assert run.recorder["a.y"][-1] == pytest.approx(2.0 * math.exp(-0.05), rel=1e-12)  # y' = -y / T, u = 0


@pytest.mark.parametrize(
    "old,new,message",
    [
        (
            'from = "robot.pos_{axis}_m"',
            'from = "robot.pos_{axs}_m"',
            "connections.2.from = 'robot.pos_{axs}_m': 'robot.pos_{axs}_m': unknown placeholder {axs}; the only placeholder is {axis}",
        ),
        (
            'from = "robot.pos_{axis}_m"',
            'from = "robot.pos_{axis_m"',
            "connections.2.from = 'robot.pos_{axis_m': 'robot.pos_{axis_m': expected '}' before end of string; the only "
            "placeholder is {axis} (write {{ }} for a brace)",
        ),
        (
            'to = "human.pos_{axis}_m"',
            'to = "human.pos_}axis_m"',
            "connections.2.to = 'human.pos_}axis_m': 'human.pos_}axis_m': Single '}' encountered in format string; the only "
            "placeholder is {axis} (write {{ }} for a brace)",
        ),
        (
            'to = "human.pos_{axis}_m"',
            'to = "human.pos_{}_m"',
            "connections.2.to = 'human.pos_{}_m': 'human.pos_{}_m': unknown placeholder {}; the only placeholder is {axis}",
        ),
    ],
)
def test_placeholders_that_do_not_exist(tmp_path, old, new, message):
    path = variant(tmp_path, PYSYS, old, new)
    with pytest.raises(ConfigError) as info:
        load_system_file(path)
    assert str(info.value) == f"{path}: {message}"


def test_relative_paths_resolve_against_the_system_file(tmp_path, monkeypatch):
    (tmp_path / "robots").mkdir()
    shutil.copy(models_dir() / "sawyer.urdf", tmp_path / "robots" / "my.urdf")
    variant(tmp_path, EXP, 'mode = "compliant"', 'mode = "compliant", urdf_path = "robots/my.urdf"', "sys.toml")
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    spec, _ = load_system_file(Path("..") / "sys.toml")
    assert spec.components["robot"].parameters["urdf_path"] == str(tmp_path / "robots" / "my.urdf")


# ------------------------------------------------------------------ URDF sanity


@pytest.mark.parametrize(
    "pattern,new,message",
    [
        (r'effort="80.0"', 'effort="0"', "joint 'right_j0' effort limit = 0.0: must be a finite number > 0 (N.m)"),
        (
            r'<mass value="2.0687" />',
            '<mass value="nan" />',
            "link 'right_arm_base_link' mass = nan: must be a finite number > 0 (kg)",
        ),
        (
            r'<mass value="5.3213" />',
            '<mass value="-5.3213" />',
            "link 'right_l0' mass = -5.3213: must be a finite number > 0 (kg)",
        ),
        (
            r'izz="0.0074031"',
            'izz="0"',
            "link 'right_arm_base_link' inertia izz = 0.0: must be a finite number > 0 (kg.m2)",
        ),
        (
            r'ixy="-4.2024E-05"',
            'ixy="inf"',
            "link 'right_arm_base_link' inertia ixy = inf: must be a finite number (kg.m2)",
        ),
        (
            r'lower="-3.0503" upper="3.0503"',
            'lower="3.0503" upper="-3.0503"',
            "joint 'right_j0' limits = [3.0503, -3.0503]: must have lower <= upper",
        ),
    ],
)
def test_urdf_sanity_names_file_link_or_joint_and_value(tmp_path, pattern, new, message):
    path = tmp_path / "bad.urdf"
    text, n = re.subn(pattern, new, URDF, count=1)
    assert n == 1
    path.write_text(text)
    with pytest.raises(ConfigError) as info:
        check_urdf(path)
    assert str(info.value) == f"{path}: {message}"


def test_urdf_empty_not_xml_not_a_robot_and_the_real_one(tmp_path):
    check_urdf(models_dir() / "sawyer.urdf")
    for text, message in (
        ("", "empty file; expected a URDF (<robot> with links and joints)"),
        ("<robot><link", "not a URDF: the XML does not parse (unclosed token: line 1, column 7)"),
        ("<sdf/>", "not a URDF: the root element is <sdf>, expected <robot>"),
    ):
        path = tmp_path / "x.urdf"
        path.write_text(text)
        with pytest.raises(ConfigError) as info:
            check_urdf(path)
        assert str(info.value) == f"{path}: {message}"


def test_a_bad_urdf_in_a_system_file_is_one_line_before_dart_reads_it(tmp_path):
    urdf = tmp_path / "zero.urdf"
    urdf.write_text(URDF.replace('effort="9.0"', 'effort="0.0"', 1))
    path = variant(tmp_path, EXP, 'mode = "compliant"', 'mode = "compliant", urdf_path = "zero.urdf"')
    with pytest.raises(ConfigError) as info:
        load_system(path)
    assert str(info.value) == (
        f"{path}: components.robot.parameters.urdf_path = '{urdf}': {urdf}: joint 'right_j4' "
        "effort limit = 0.0: must be a finite number > 0 (N.m)"
    )


# ------------------------------------------------------------------ step budget


def test_budget_figures_by_hand():
    s = load_scenario("paper-sim")
    b = scenario_budget(s, "paper-sim.toml")
    # sinusoid arc length over x in [-0.7, -0.1]: integral of sqrt(1 + (A w cos(w x + phi))^2), by scipy quad
    from scipy.integrate import quad

    p = s.path
    arc = quad(
        lambda x: math.sqrt(
            1 + (p.amplitude_m * p.omega_rad_per_m * math.cos(p.omega_rad_per_m * x + p.phase_rad)) ** 2
        ),
        p.x_start_m,
        p.x_end_m,
        limit=200,
    )[0]
    per_iteration = arc / 0.05 + 0.6 / 0.3
    assert b.steps == pytest.approx(8 * per_iteration / 0.04, rel=1e-5)
    assert b.bound == math.ceil(8 * (600 / 0.04 + 10 * (1 + 1 / (0.3 * 0.04)))) + 10
    tiny = s.model_copy(update={"simulation": s.simulation.model_copy(update={"step_s": 1e-9})})
    with pytest.raises(ConfigError) as info:
        check_budget(scenario_budget(tiny, "f.toml"))
    message = str(info.value)
    assert message.startswith("f.toml: simulation.step_s = 1e-09: the run is too long: expected 1.82e+11 steps")
    given = re.search(rf"the limit is {DEFAULT_MAX_STEPS:,} steps: pass --max-steps (\d+) to run it anyway", message)
    assert int(given.group(1)) == pytest.approx(8 * per_iteration / 1e-9, rel=1e-5)
    assert check_budget(scenario_budget(tiny, "f.toml"), limit=10**12).steps < 10**12


def test_fixed_time_budget_and_record_size(tmp_path):
    text = (
        (models_dir() / "systems" / "human-sensor-fmu.toml")
        .read_text()
        .replace("stop_time_s = 10.0", "stop_time_s = 1e12")
    )
    path = tmp_path / "long.toml"
    path.write_text(text)
    spec, _ = load_system_file(path)
    b = system_budget(spec, None, str(path), columns=7)
    assert b.steps == 1e15 and b.rows == 1e15 and b.record_bytes == 1e15 * 7 * 18
    assert main(["simulate", str(path), "--out", str(tmp_path / "out"), "--no-progress"]) == 2
    assert not (tmp_path / "out").exists()


def test_cli_refuses_a_long_run_and_names_the_override(tmp_path, capsys):
    path = variant(tmp_path, SIM, "step_s = 0.04", "step_s = 1e-9")
    assert main(["simulate", str(path), "--method", "none", "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith(f"error: {path}: simulation.step_s = 1e-09: the run is too long")
    assert "--max-steps" in err and not (tmp_path / "out").exists()
    assert main(["reproduce", str(path), "--max-steps", "1000", "--out", str(tmp_path / "out")]) == 2
    assert "per run (4 runs); the limit is 1,000 steps" in capsys.readouterr().err


def test_check_command_validates_and_prints_the_budget(capsys):
    assert main(["check", "paper-sim"]) == 0
    out = capsys.readouterr().out
    assert "valid scenario file 'paper-sim'" in out and "at most 126,757" in out
    assert main(["check", str(models_dir() / "systems" / "paper-sim-python.toml")]) == 0
    assert "built without running (3 components, 15 connections)" in capsys.readouterr().out


def test_users_with_a_scenario_file_and_method_after_kind(tmp_path, capsys):
    assert main(["simulate", "paper-sim", "--users", "2"]) == 2
    assert "--users runs simulated users of a system file; paper-sim is a scenario file" in capsys.readouterr().err
    typo = variant(tmp_path, PYSYS, "[system]", "[sytem]")
    assert main(["simulate", str(typo)]) == 2
    assert "did you mean [system] for [sytem]?" in capsys.readouterr().err
    assert main(["simulate", "paper-sim"]) == 2
    assert "--method is required for a scenario file" in capsys.readouterr().err


# ------------------------------------------------------------------ CC with flags


def test_cc_with_flags_is_split_and_used(tmp_path, monkeypatch):
    cc = shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        pytest.skip("no C compiler")
    monkeypatch.setenv("CC", f"{os.path.basename(cc)} -DWPL_FLAG_SEEN=1")
    assert find_compiler() == [cc, "-DWPL_FLAG_SEEN=1"]
    src = tmp_path / "f.c"
    src.write_text("#ifndef WPL_FLAG_SEEN\n#error CC flags were dropped\n#endif\nint f(void) { return 1; }\n")
    assert compile_shared_library([src], [fmi_include_dir()], tmp_path / "f.so").is_file()
    monkeypatch.setenv("CC", "no-such-cc-xyz -m64")
    with pytest.raises(
        BuildError, match=r"no C compiler: 'no-such-cc-xyz' \(from CC = 'no-such-cc-xyz -m64'\) is not on PATH"
    ):
        find_compiler()


# ------------------------------------------------------------------ every bad FMU in one line


def rezip(src: Path, dst: Path, change) -> Path:
    with zipfile.ZipFile(src) as a, zipfile.ZipFile(dst, "w") as b:
        for info in a.infolist():
            data = change(info.filename, a.read(info.filename))
            if data is not None:
                b.writestr(info.filename, data)
    return dst


def md(old: bytes, new: bytes):
    return lambda name, data: data.replace(old, new) if name == "modelDescription.xml" else data


def write(path: Path, data: bytes) -> Path:
    path.write_bytes(data)
    return path


LIB = f"binaries/{fmpy.platform}/lag{fmpy.sharedLibraryExtension}"


@pytest.mark.parametrize(
    "make,problem",
    [
        (
            lambda d, g: write(d / "zero.fmu", b""),
            "is empty (0 bytes); an FMU is a zip archive with modelDescription.xml",
        ),
        (
            lambda d, g: write(d / "text.fmu", b"hello, world"),
            "is not a zip archive (an FMU is one; this file starts with b'hello, w')",
        ),
        (
            lambda d, g: write(d / "cut.fmu", g.read_bytes()[:600]),
            "is a truncated or damaged zip archive (600 bytes: it starts like a zip but its central directory is missing)",
        ),
        (
            lambda d, g: rezip(g, d / "nomd.fmu", lambda n, b: None if n == "modelDescription.xml" else b),
            "has no modelDescription.xml at the top of the archive",
        ),
        (
            lambda d, g: rezip(g, d / "xml.fmu", lambda n, b: b[:200] if n == "modelDescription.xml" else b),
            # cut inside the attributes of <fmiModelDescription>, which starts line 2: the unclosed token is there
            "has a modelDescription.xml that is not well-formed XML: unclosed token: line 2, column 0",
        ),
        (
            lambda d, g: rezip(g, d / "v1.fmu", md(b'fmiVersion="2.0"', b'fmiVersion="1.0"')),
            'is an FMI 1.0 FMU; wpl-mbd runs FMI 2.0 co-simulation FMUs (fmiVersion="2.0")',
        ),
        (
            lambda d, g: rezip(g, d / "v3.fmu", md(b'fmiVersion="2.0"', b'fmiVersion="3.0"')),
            'is an FMI 3.0 FMU; wpl-mbd runs FMI 2.0 co-simulation FMUs (fmiVersion="2.0")',
        ),
        (
            lambda d, g: rezip(g, d / "me.fmu", md(b"<CoSimulation", b"<ModelExchange")),
            "is model exchange only (a <ModelExchange> element, no <CoSimulation>); wpl-mbd runs FMI 2.0 co-simulation FMUs",
        ),
        (
            lambda d, g: rezip(g, d / "schema.fmu", md(b'causality="input"', b'causality="inlet"')),
            "has a modelDescription.xml that breaks the FMI 2.0 schema: ERROR (line 10, column 0): Element 'ScalarVariable', "
            "attribute 'causality': [facet 'enumeration'] The value 'inlet' is not an element of the set {'parameter', "
            "'calculatedParameter', 'input', 'output', 'local', 'independent'}. (and ",
        ),
        (
            lambda d, g: rezip(g, d / "nosrc.fmu", lambda n, b: None if n == LIB else b),
            f"has no binary for {fmpy.platform} (binaries/{fmpy.platform}/lag{fmpy.sharedLibraryExtension}) and no "
            "<SourceFiles> to compile; binaries for: none",
        ),
        (
            lambda d, g: rezip(
                g,
                d / "missing.fmu",
                lambda n, b: (
                    None
                    if n == LIB
                    else b.replace(
                        b'canHandleVariableCommunicationStepSize="true"/>',
                        b'canHandleVariableCommunicationStepSize="true"><SourceFiles><File name="lag.c"/></SourceFiles></CoSimulation>',
                    )
                    if n == "modelDescription.xml"
                    else b
                ),
            ),
            f"has no binary for {fmpy.platform} and its <SourceFiles> lists files that are not in sources/: ['lag.c']",
        ),
        (
            lambda d, g: rezip(g, d / "foreign.fmu", lambda n, b: b"\x7fELF" + bytes(60) if n == LIB else b),
            f"has a library {LIB} that does not load: ",
        ),
    ],
)
def test_every_bad_fmu_gets_one_line(tmp_path, lag, make, problem):
    bad = make(tmp_path, lag)
    with pytest.raises(ComponentError) as info:
        FmuComponent("human", bad)
    message = str(info.value)
    assert "\n" not in message
    assert message.startswith(f"component 'human': FMU {bad.resolve()} {problem}")


def test_a_truncated_library_is_loaded_in_a_child_first(tmp_path, lag):
    bad = rezip(lag, tmp_path / "cut-so.fmu", lambda n, b: b[:3000] if n == LIB else b)
    with pytest.raises(ComponentError) as info:
        check_fmu_file(bad, "human")
    # the child dies of a signal (SIGBUS here) or the loader reports the short file: one line either way
    assert re.fullmatch(
        rf"component 'human': FMU {re.escape(str(bad))} has a library {re.escape(LIB)} that "
        r"(crashes the process loading it \(SIG[A-Z]+\); is it truncated or built for another machine\?"
        r"|does not load: .*)",
        str(info.value),
    )


def test_a_library_without_fmi_functions(tmp_path, lag):
    src = tmp_path / "nofmi.c"
    src.write_text("int not_fmi(void) { return 0; }\n")
    so = compile_shared_library([src], [fmi_include_dir()], tmp_path / "nofmi.so")
    bad = rezip(lag, tmp_path / "nofmi.fmu", lambda n, b: so.read_bytes() if n == LIB else b)
    with pytest.raises(
        ComponentError,
        match=r"has a library .* without the FMI 2.0 functions fmi2Instantiate, "
        r"fmi2FreeInstance, fmi2SetupExperiment",
    ):
        check_fmu_file(bad, "human")


def test_a_directory_given_as_an_fmu(tmp_path):
    (tmp_path / "x.fmu").mkdir()
    with pytest.raises(ComponentError, match=r"FMU .*x.fmu is a directory; expected an .fmu file \(a zip archive\)"):
        FmuComponent("human", tmp_path / "x.fmu")


def test_valid_fmus_of_other_tools_still_pass(tmp_path, lag):
    """Directory entries, other platforms, documentation, resources, a BOM and a CRLF model description."""
    other = tmp_path / "tool.fmu"
    with zipfile.ZipFile(lag) as a, zipfile.ZipFile(other, "w", zipfile.ZIP_DEFLATED) as b:
        for folder in ("binaries/", f"binaries/{fmpy.platform}/", "binaries/win64/", "documentation/", "resources/"):
            b.writestr(zipfile.ZipInfo(folder), b"")
        b.writestr("modelDescription.xml", b"\xef\xbb\xbf" + a.read("modelDescription.xml").replace(b"\n", b"\r\n"))
        b.writestr(LIB, a.read(LIB))
        b.writestr("binaries/win64/lag.dll", b"MZ not loaded here")
        b.writestr("documentation/index.html", "<html></html>")
        b.writestr("resources/table.csv", "0,1\n")
    assert validate_fmu(str(other)) == []
    check_fmu_file(other, "lag")
    c = FmuComponent("lag", other, {"T": 0.5, "y0": 1.0})
    c.initialize(0.0)
    c.do_step(0.0, 0.1)
    assert c.get_outputs()["y"] == pytest.approx(math.exp(-0.1 / 0.5), rel=1e-12)
    c.terminate()


def test_a_bad_fmu_in_a_system_file_names_the_file_and_key(tmp_path):
    (tmp_path / "empty.fmu").write_bytes(b"")
    path = tmp_path / "s.toml"
    path.write_text(
        'connections = []\n\n[system]\nname = "s"\ndescription = ""\nstep_s = 0.01\nstop_time_s = 0.1\n\n'
        '[components.human]\nkind = "fmu"\nmodel = "empty.fmu"\n'
    )
    with pytest.raises(ConfigError) as info:
        load_system(path)
    assert str(info.value) == (
        f"{path}: components.human.model = 'empty.fmu': FMU {tmp_path / 'empty.fmu'} is empty "
        "(0 bytes); an FMU is a zip archive with modelDescription.xml"
    )
