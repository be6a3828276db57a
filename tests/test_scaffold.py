"""wpl-mbd new-model: a new model of either kind, written into a copy of the project, builds,
validates (fmpy), runs in its system file and passes its generated test before any physics is changed."""

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def project(tmp_path_factory):
    """A copy of the project (package, FMU sources, models, test helpers), as a user's checkout."""
    root = tmp_path_factory.mktemp("project")
    for d in ("wpl_mbd", "fmus", "models"):  # not fmus/build: the copy builds its own FMUs
        shutil.copytree(
            ROOT / d,
            root / d,
            ignore=shutil.ignore_patterns("__pycache__", "*.pyc", *(("build",) if d == "fmus" else ())),
        )
    (root / "tests").mkdir()
    for f in ("conftest.py", "fmu_harness.py"):
        shutil.copy2(ROOT / "tests" / f, root / "tests" / f)
    return root


def cli(root, *args, check=True):
    env = {**os.environ, "PYTHONPATH": str(root), "WPL_MBD_FMU_CACHE": str(root / ".fmu-cache")}
    proc = subprocess.run([sys.executable, "-m", *args], cwd=root, env=env, capture_output=True, text=True)
    if check:
        assert proc.returncode == 0, proc.stdout + proc.stderr
    return proc


@pytest.mark.parametrize("kind", ["fmu", "python"])
def test_new_model_builds_validates_runs_and_passes_its_test(project, kind):
    name = f"my_human_{kind}"
    out = cli(project, "wpl_mbd.cli", "new-model", name, "--from", "spring_human", "--kind", kind).stdout
    model = project / "fmus" / name if kind == "fmu" else project / "wpl_mbd" / "components" / f"{name}.py"
    system, test = project / "models" / "systems" / f"{name}.toml", project / "tests" / f"test_{name}.py"
    for path in (model, system, test):
        assert path.exists() and f"wrote {path}" in out
    if kind == "fmu":
        assert sorted(p.name for p in model.iterdir()) == sorted(["config.h", f"{name}.c", "model.toml"])
        built = cli(project, "wpl_mbd.cli", "build-fmus", name).stdout
        fmu = project / "fmus" / "build" / f"{name}.fmu"
        assert built.strip() == f"{name}: {fmu}"
        check = cli(project, "fmpy", "validate", str(fmu), check=False)
        assert check.returncode == 0 and check.stdout.strip() == "No problems found.", check.stdout + check.stderr
    else:
        assert f'("python", "{name}")' in (project / "wpl_mbd" / "assembly" / "registry.py").read_text()
    run = cli(
        project,
        "wpl_mbd.cli",
        "simulate",
        str(system),
        "--iterations",
        "2",
        "--no-progress",
        "--out",
        str(project / "results" / name),
    ).stdout
    assert "proposed  converged" in run and (project / "results" / name / "metrics.json").is_file()
    tested = cli(project, "pytest", "-q", "-p", "no:cacheprovider", str(test))
    assert "3 passed" in tested.stdout


@pytest.mark.parametrize(
    "args, message",
    [
        (["spring_human"], "a model of that name exists already"),
        (["Bad-Name"], "must be a lower-case identifier"),
        (["sensor_copy", "--from", "ft_sensor"], "new-model writes human models"),
        (["x_human", "--from", "msd_humn"], "not a fmu model; fmu models: ["),
        (["x_human", "--kind", "python", "--from", "ideal_robot"], "new-model writes human models"),
    ],
)
def test_new_model_refuses_before_writing(project, args, message):
    before = sorted(str(p) for p in project.rglob("*"))
    proc = cli(project, "wpl_mbd.cli", "new-model", *args, check=False)
    assert proc.returncode == 2 and message in proc.stderr and proc.stderr.startswith("error: ")
    assert sorted(str(p) for p in project.rglob("*")) == before
