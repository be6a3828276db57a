"""Issue 20, item 5: inputs that ended in a traceback, a wrong message or a wrong exit code now end in
one line and the right exit code, through the real command (in-process ``main`` or a subprocess):
a UTF-8 BOM (accepted), a misspelt table or key (did you mean), a 5000-deep array (the nesting
limit), component and port names that are not names, a 250-character ``new-model`` name, a
read-only ``fmus/build`` (a build folder of the user's own), ``exit()`` inside a non-isolated FMU
(a nonzero exit and the line naming the component, the call and the time), a NaN in a study."""

from __future__ import annotations

import os
import shutil
import stat
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import build_test_fmu
from fault_fmus import C_SOURCE, XML, build_fault_fmu, system_file

from wpl_mbd.cli import main
from wpl_mbd.components.fmu import EXIT_INSIDE_FMU
from wpl_mbd.config import models_dir
from wpl_mbd.config.loading import MAX_NESTING
from wpl_mbd.runs import read_timeseries

ROOT = Path(__file__).resolve().parents[1]
SIM = (models_dir() / "paper-sim.toml").read_text()
FMU_SYSTEM = (models_dir() / "systems" / "human-sensor-fmu.toml").read_text()
PYSYS = (
    (models_dir() / "systems" / "paper-sim-python.toml")
    .read_text()
    .replace('"../paper-sim.toml"', f'"{(models_dir() / "paper-sim.toml").as_posix()}"')
)
NAME_RULE = (
    "is not a name: a letter or '_', then letters, digits, '_' or '-', at most 64 characters "
    "(it names columns component.port of the record)"
)


def run(*args: str) -> tuple[int, str, str]:
    """``wpl-mbd ARGS`` in this process: (exit code, stdout, stderr)."""
    import contextlib
    import io

    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main([*args, "--no-progress"])
    return code, out.getvalue(), err.getvalue()


def cli(*args: str, env: dict | None = None, cwd: Path | None = None, prefix: tuple = ()):
    """``wpl-mbd ARGS`` in a process of its own."""
    return subprocess.run(
        [*prefix, sys.executable, "-m", "wpl_mbd.cli", *args, "--no-progress"],
        env={**os.environ, "PYTHONPATH": str(ROOT), **(env or {})},
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=600,
    )


def write(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


# ------------------------------------------------------------------ 1. a UTF-8 byte order mark: accepted


def test_a_utf8_bom_is_skipped_the_file_checks_as_without_it(tmp_path):
    plain, bom = tmp_path / "plain.toml", tmp_path / "bom.toml"
    plain.write_bytes(SIM.encode())
    bom.write_bytes(b"\xef\xbb\xbf" + SIM.encode())
    code, out, err = run("check", str(bom))
    assert (code, err) == (0, "")
    assert out.startswith(f"{bom}: valid scenario file 'paper-sim'; ")
    assert out.replace(str(bom), "F") == run("check", str(plain))[1].replace(str(plain), "F")


# ------------------------------------------------------------------ 2. did you mean


SCENARIO_TABLES = (
    "['adam', 'analysis', 'convergence', 'human', 'ilc', 'learning', 'path', 'planner', 'robot', 'scenario', "
    "'simulation', 'spatial_ilc', 'waypoints']"
)
COMPONENT_KEYS = "['isolate', 'kind', 'model', 'parameters', 'start', 'step_s', 'step_timeout_s']"


@pytest.mark.parametrize(
    "base, old, new, line",
    [
        (
            SIM,
            "[planner]",
            "[planer]",
            f"[planer]: unknown table; allowed here: {SCENARIO_TABLES}; did you mean [planner]?",
        ),
        (
            SIM,
            "speed_m_per_s = ",
            "sped_m_per_s = ",
            "planner.sped_m_per_s = 0.05: unknown key; allowed keys here: ['hand_path_point_spacing_m', "
            "'path_point_spacing_m', 'progress', 'replan_from', 'return_speed_m_per_s', 'speed_m_per_s']; "
            "did you mean speed_m_per_s?",
        ),
        (
            PYSYS,
            'model = "ideal_robot"',
            'modle = "ideal_robot"',
            f"components.robot.modle = 'ideal_robot': unknown key; allowed keys here: {COMPONENT_KEYS}; "
            "did you mean model?",
        ),
        (
            FMU_SYSTEM,
            "parameters = { stiffness",
            "paramters = { stiffness",
            f"[components.human.paramters]: unknown table; allowed here: {COMPONENT_KEYS}; "
            "did you mean [components.human.parameters]?",
        ),
        (
            FMU_SYSTEM,
            "[[connections]]",
            "[[conections]]",
            "[[conections]]: unknown table; allowed here: ['analysis', 'components', 'connections', 'system']; "
            "did you mean [[connections]]?",
        ),
        (  # nothing close: no guess
            SIM,
            "[planner]",
            "[xyz]\nq = 1\n[planner]",
            f"[xyz]: unknown table; allowed here: {SCENARIO_TABLES}",
        ),
    ],
    ids=["scenario-table", "scenario-key", "system-key", "system-table", "system-array-of-tables", "no-guess"],
)
def test_an_unknown_table_or_key_names_the_closest_allowed_one(tmp_path, base, old, new, line):
    assert old in base
    path = write(tmp_path / "typo.toml", base.replace(old, new, 1))
    assert run("check", str(path)) == (2, "", f"error: {path}: {line}\n")


def test_a_study_key_misspelt_is_named_with_the_closest_one(tmp_path):
    path = write(
        tmp_path / "typo-study.toml",
        f'[study]\nname = "typo"\ndescription = "x"\nsystem = "{models_dir().as_posix()}/systems/paper-sim-python.toml"'
        '\nmetric = ["force_function"]\n',
    )
    out = tmp_path / "out"
    assert run("sweep", str(path), "--out", str(out)) == (
        2,
        "",
        f"error: {path}: study.metric = ['force_function']: unknown key; allowed keys here: ['description', "
        "'iterations', 'method', 'metrics', 'name', 'system', 'timeseries']; did you mean metrics?\n",
    )
    assert not out.exists()


# ------------------------------------------------------------------ 3. nesting


@pytest.mark.parametrize("opening, closing", [("[", "]"), ("{ a = ", " }")], ids=["arrays", "inline-tables"])
def test_a_5000_deep_value_is_refused_with_the_nesting_limit(tmp_path, opening, closing):
    path = write(tmp_path / "deep.toml", SIM + "\n\n[extra]\nx = " + opening * 5000 + "1" + closing * 5000 + "\n")
    line = SIM.count("\n") + 4
    assert run("check", str(path)) == (
        2,
        "",
        f"error: {path}: nests arrays or tables 5000 levels deep at line {line}; "
        f"at most {MAX_NESTING} levels are allowed\n",
    )


def test_brackets_inside_strings_and_comments_do_not_count(tmp_path):
    many = "[" * 150 + "{" * 150  # 300 openings, none of them nesting
    q3, a3 = '"' * 3, "'" * 3
    lines = SIM.splitlines()
    at = next(i for i, line in enumerate(lines) if line.startswith("description = "))
    lines[at : at + 1] = [
        f"# {many}",
        f"description = {q3}{many}",
        f'\\" ""{many}{a3}',  # an escaped quote and quotes inside the multi-line string
        f"{q3} # {many}",
    ]
    extra = ["[extra_strings]", f"b = '{many}'", f'c = "{many}\\""', f"d = {a3}{many}{a3}"]
    path = write(tmp_path / "strings.toml", "\n".join(lines + extra) + "\n")
    code, _, err = run("check", str(path))
    assert code == 2 and err.startswith(f"error: {path}: [extra_strings]: unknown table;"), err  # parsed


# ------------------------------------------------------------------ 4. component and port names


def test_a_component_name_that_is_not_a_name_is_refused_at_load_in_one_line(tmp_path):
    text = FMU_SYSTEM.replace("[components.sensor]", '[components."a,b\\nc"]').replace(
        'to = "sensor.force_{axis}_N"', 'to = "a,b\\nc.force_{axis}_N"'
    )
    path = write(tmp_path / "names.toml", text)
    out = tmp_path / "out"
    proc = cli("simulate", str(path), "--out", str(out))
    assert (proc.returncode, proc.stdout) == (2, "")
    assert proc.stderr == f"error: {path}: components: component name 'a,b\\nc' {NAME_RULE}\n"
    assert not out.exists()  # refused before any work


@pytest.mark.parametrize(
    "old, new, line",
    [
        (
            'to = "sensor.force_{axis}_N"',
            'to = "sensor.force,{axis}_N"',
            "connections.0.to = 'sensor.force,{axis}_N': port 'force,{axis}_N' " + NAME_RULE,
        ),
        (
            "[components.sensor]",
            f"[components.{'s' * 65}]",
            f"components: component name '{'s' * 65}' (65 characters) " + NAME_RULE,
        ),
    ],
    ids=["port-with-comma", "65-characters"],
)
def test_port_names_and_long_names_are_refused(tmp_path, old, new, line):
    path = write(tmp_path / "names.toml", FMU_SYSTEM.replace(old, new, 1))
    assert run("check", str(path)) == (2, "", f"error: {path}: {line}\n")


def test_a_64_character_component_name_with_a_hyphen_is_a_name(tmp_path):
    name = "s-" + "x" * 62
    text = FMU_SYSTEM.replace("[components.sensor]", f"[components.{name}]").replace('"sensor.', f'"{name}.')
    code, out, err = run("check", str(write(tmp_path / "ok.toml", text)))
    assert (code, err) == (0, "") and "valid system file 'human-sensor-fmu'" in out


# ------------------------------------------------------------------ 5. new-model NAME


@pytest.mark.parametrize(
    "name, shown",
    [
        ("a" * 250, f"{'a' * 64!r}... (250 characters)"),
        ("b" * 65, f"{'b' * 65!r} (65 characters)"),
        ("class", "'class' (a Python keyword)"),
    ],
    ids=["250-characters", "65-characters", "keyword"],
)
def test_new_model_refuses_a_long_or_keyword_name_in_one_line_before_writing(name, shown):
    before = {d: sorted(os.listdir(ROOT / d)) for d in ("fmus", "tests", "models/systems", "wpl_mbd/components")}
    assert run("new-model", name) == (
        2,
        "",
        f"error: NAME = {shown}: must be a lower-case identifier (a letter, then letters, digits, _; at most 64 "
        "characters, not a Python keyword), e.g. saturating_spring\n",
    )
    assert {d: sorted(os.listdir(ROOT / d)) for d in before} == before


# ------------------------------------------------------------------ 6. a shared install: fmus/build not writable


@pytest.fixture
def project(tmp_path):
    """A copy of the project (package, FMU sources, models) with an empty fmus/build, as a shared install."""
    root = tmp_path / "project"
    for d in ("wpl_mbd", "fmus", "models"):
        shutil.copytree(
            ROOT / d,
            root / d,
            ignore=shutil.ignore_patterns("__pycache__", *(("build",) if d == "fmus" else ())),
        )
    (root / "fmus" / "build").mkdir()
    return root


def _unwritable(build: Path) -> tuple[str, tuple, str]:
    """Make ``build`` a folder the CLI cannot write: (how, the command prefix that does it, the OS's reason).

    Not root: mode 0555. Root (who writes through mode bits): a read-only bind mount in a mount
    namespace of the command's own (``unshare -m``). Where neither works, a file where the folder
    should be: the write probe fails the same way (mkdir), the decision is the same."""
    if os.geteuid() != 0:
        build.chmod(0o555)
        return "mode 0555", (), "Permission denied"
    script = 'mount --bind "$1" "$1" && mount -o remount,ro,bind "$1" "$1" && shift && exec "$@"'
    prefix = ("unshare", "-m", "sh", "-c", script, "sh", str(build))
    if shutil.which("unshare"):
        probe = subprocess.run([*prefix, "sh", "-c", f'! touch "{build}/probe"'], capture_output=True)
        if probe.returncode == 0 and not (build / "probe").exists():
            return "read-only bind mount", prefix, "Read-only file system"
    build.rmdir()
    build.write_text("a file where the folder should be\n")
    return "a file in place of fmus/build", (), "Not a directory"


def test_a_read_only_fmus_build_builds_into_a_private_folder_of_the_user(project, tmp_path):
    build = project / "fmus" / "build"
    how, prefix, _ = _unwritable(build)
    xdg = tmp_path / "xdg"
    env = {
        "PYTHONPATH": str(project),
        "XDG_CACHE_HOME": str(xdg),
        "WPL_MBD_FMU_CACHE": str(tmp_path / "fmu-cache"),
        "MPLCONFIGDIR": str(tmp_path / "mpl"),
    }
    proc = cli("check", "models/systems/human-sensor-fmu.toml", env=env, cwd=project, prefix=prefix)
    assert (proc.returncode, proc.stderr) == (0, ""), how
    assert proc.stdout.startswith("models/systems/human-sensor-fmu.toml: valid system file 'human-sensor-fmu'")
    own = xdg / "wpl-mbd" / "fmus-build"
    assert sorted(p.name for p in own.glob("*.fmu")) == ["ft_sensor.fmu", "msd_human.fmu"], how
    assert stat.S_IMODE(own.stat().st_mode) == 0o700 and stat.S_IMODE(own.parent.stat().st_mode) == 0o700
    assert not build.is_dir() or list(build.iterdir()) == []  # nothing written there
    # a second command uses them as built (up to date: no compile)
    stamps = {p.name: p.stat().st_mtime_ns for p in own.glob("*.fmu")}
    assert cli("check", "models/systems/human-sensor-fmu.toml", env=env, cwd=project, prefix=prefix).returncode == 0
    assert {p.name: p.stat().st_mtime_ns for p in own.glob("*.fmu")} == stamps


def test_no_folder_to_build_into_is_one_line_naming_both_and_the_way_out(project, tmp_path):
    build = project / "fmus" / "build"
    how, prefix, reason = _unwritable(build)
    xdg = build / "xdg"  # inside the folder that cannot be written
    env = {
        "PYTHONPATH": str(project),
        "XDG_CACHE_HOME": str(xdg),
        "WPL_MBD_FMU_CACHE": str(tmp_path / "fmu-cache"),
        "MPLCONFIGDIR": str(tmp_path / "mpl"),
    }
    proc = cli("check", "models/systems/human-sensor-fmu.toml", env=env, cwd=project, prefix=prefix)
    assert (proc.returncode, proc.stdout) == (2, ""), how
    assert proc.stderr == (
        f"error: cannot build FMUs: {build} is not writable and your build folder {xdg}/wpl-mbd/fmus-build "
        f"cannot be created or read: {reason}; allowed: a folder of your own with mode 0700 (set XDG_CACHE_HOME "
        "to move it), or build them with `wpl-mbd build-fmus --out DIR` and name DIR/<model>.fmu in the system "
        "file\n"
    ), how


def test_a_build_folder_open_to_others_is_refused_as_the_users_own(project, tmp_path):
    """The user's build folder must be private: one others can enter is refused (its FMUs could be swapped)."""
    build = project / "fmus" / "build"
    how, prefix, _ = _unwritable(build)
    xdg = tmp_path / "xdg"
    own = xdg / "wpl-mbd" / "fmus-build"
    own.mkdir(parents=True)
    own.chmod(0o755)
    env = {
        "PYTHONPATH": str(project),
        "XDG_CACHE_HOME": str(xdg),
        "WPL_MBD_FMU_CACHE": str(tmp_path / "fmu-cache"),
        "MPLCONFIGDIR": str(tmp_path / "mpl"),
    }
    proc = cli("check", "models/systems/human-sensor-fmu.toml", env=env, cwd=project, prefix=prefix)
    assert (proc.returncode, proc.stdout) == (2, ""), how
    assert proc.stderr == (
        f"error: cannot build FMUs: {build} is not writable and your build folder {own} has mode 0o755, open to "
        "group or others; allowed: a folder of your own with mode 0700 (set XDG_CACHE_HOME to move it), or build "
        "them with `wpl-mbd build-fmus --out DIR` and name DIR/<model>.fmu in the system file\n"
    ), how
    assert list(own.iterdir()) == []
    own.chmod(0o700)
    assert cli("check", "models/systems/human-sensor-fmu.toml", env=env, cwd=project, prefix=prefix).returncode == 0


# ------------------------------------------------------------------ 7. exit() inside a non-isolated FMU


@pytest.fixture(scope="module")
def exit_fmus(tmp_path_factory):
    d = tmp_path_factory.mktemp("exit-fmus")
    return {
        0: build_test_fmu(d, "fault_exit0", C_SOURCE.replace("FAULT", "exit(0);"), XML.format(name="fault_exit0")),
        3: build_fault_fmu(d, "exit"),  # exit(3)
        "loading": build_test_fmu(  # exit(0) in a constructor of its library, when WPL_TEST_EXIT_AT_LOAD is set
            d,
            "fault_exit_at_load",
            C_SOURCE.replace("FAULT", "exit(0);")
            + '__attribute__((constructor)) static void at_load(void) { if (getenv("WPL_TEST_EXIT_AT_LOAD")) exit(0); }\n',
            XML.format(name="fault_exit_at_load"),
        ),
    }


def _exit_line(status: int, code: int) -> str:
    return (
        f"error: component 'f' at t = 0.5 s: the process ended inside its call fmi2DoStep (the FMU's code called "
        f"exit({status})); exit status {code}; a run folder keeps the samples recorded before it, isolate = true "
        "on the component makes this an error of the run\n"
    )


@pytest.mark.parametrize("status, code", [(0, EXIT_INSIDE_FMU), (3, 3)], ids=["exit-0", "exit-3"])
def test_exit_inside_an_fmu_is_a_nonzero_exit_with_the_component_call_and_time(exit_fmus, tmp_path, status, code):
    path = system_file(tmp_path, exit_fmus[status], 0.5, 0.01, 1.0)
    out = tmp_path / "out"
    proc = cli("simulate", str(path), "--out", str(out))
    assert (proc.returncode, proc.stdout, proc.stderr) == (code, "", _exit_line(status, code))
    columns, rows = read_timeseries(out / "timeseries.csv")  # the CSV's lines, then the rows only handed to the OS
    assert columns == ["time_s", "f.y"] and len(rows) == 51  # t = 0 .. 0.5 s: every point before the call


def test_exit_while_loading_the_fmu_library_is_told_too(exit_fmus, tmp_path):
    path = system_file(tmp_path, exit_fmus["loading"], 0.5, 0.01, 1.0)
    proc = cli("simulate", str(path), "--out", str(tmp_path / "out"), env={"WPL_TEST_EXIT_AT_LOAD": "1"})
    assert (proc.returncode, proc.stdout) == (EXIT_INSIDE_FMU, "")
    assert proc.stderr == (
        "error: component 'f': the process ended while loading the FMU library (the FMU's code called exit(0)); "
        "exit status 70; isolate = true on the component makes this an error of the run\n"
    )


def test_exit_inside_an_isolated_fmu_is_told_once_by_the_parent(exit_fmus, tmp_path):
    path = system_file(tmp_path, exit_fmus[0], 0.5, 0.01, 1.0, isolate=True)
    proc = cli("simulate", str(path), "--out", str(tmp_path / "out"))
    assert proc.returncode == 1
    assert proc.stderr == (
        "error: ComponentError: component 'f' at t = 0.5 s: fmi2DoStep: the FMU's process exited with status 0 "
        "(isolate = true: the run stopped here, its record is kept)\n"
    )


def test_a_normal_exit_after_fmu_calls_keeps_its_status(tmp_path):
    code = (
        "import sys\n"
        "from wpl_mbd.components.fmu import FmuComponent\n"
        "c = FmuComponent('h', 'msd_human')\n"
        "c.initialize(0.0)\n"
        "c.do_step(0.0, 0.001)\n"
        "c.terminate()\n"
        "sys.exit(5)\n"
    )
    proc = subprocess.run(
        [sys.executable, "-c", code], env={**os.environ, "PYTHONPATH": str(ROOT)}, capture_output=True, text=True
    )
    assert (proc.returncode, proc.stderr) == (5, "")


# ------------------------------------------------------------------ 8. a NaN in a study


@pytest.mark.parametrize(
    "vary, line",
    [
        (
            'key = "scenario.adam.reset_each_iteration"\nvalues = [nan]',
            "vary.0: values.0 = nan (a value of scenario.adam.reset_each_iteration): not a finite number; "
            "inf and nan are not allowed",
        ),
        (
            'keys = ["human.stiffness_N_per_m", "scenario.adam.beta1"]\nvalues = [[1.0, 0.9], [2.0, -inf]]',
            "vary.0: values.1.1 = -inf (a value of scenario.adam.beta1): not a finite number; inf and nan are not "
            "allowed",
        ),
    ],
    ids=["one-key", "joint-points"],
)
def test_a_nan_in_a_study_is_named_not_finite_with_its_key(tmp_path, vary, line):
    path = write(
        tmp_path / "nan.toml",
        f'[study]\nname = "nan"\ndescription = "x"\nsystem = "{models_dir().as_posix()}/systems/paper-sim-python.toml"'
        f'\nmetrics = ["force_function"]\n\n[[vary]]\n{vary}\n',
    )
    out = tmp_path / "out"
    assert run("sweep", str(path), "--out", str(out)) == (2, "", f"error: {path}: {line}\n")
    assert not out.exists()


def test_a_nan_where_a_union_of_types_is_allowed_is_not_finite_not_a_boolean(tmp_path):
    path = write(
        tmp_path / "nan-swap.toml",
        f'[study]\nname = "nan"\ndescription = "x"\nsystem = "{models_dir().as_posix()}/systems/paper-sim-python.toml"'
        '\nmetrics = ["force_function"]\n\n[swaps.human.a]\nparameters = { stiffness_N_per_m = nan }\n',
    )
    assert run("sweep", str(path), "--out", str(tmp_path / "out")) == (
        2,
        "",
        f"error: {path}: swaps.human.a.parameters.stiffness_N_per_m = nan: must be a finite number (inf and nan "
        "are not allowed here)\n",
    )
