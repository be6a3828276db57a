"""The Python API (wpl_mbd.api): the examples of docs/python-api.md run as written, and the API's numbers
equal the files the commands write for the same file (time series, iteration records, metrics.json,
analysis.json, the run folder) and its errors the commands' messages."""

import csv
import json
import os
import re
import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest

import wpl_mbd
from wpl_mbd import api
from wpl_mbd.analysis.report import to_jsonable
from wpl_mbd.cli import main
from wpl_mbd.errors import ConfigError

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "docs" / "python-api.md"
MODELS = ROOT / "models"

# case: (file, wpl-mbd simulate arguments, the same as run() arguments, the time series file)
CASES = {
    "scenario": ("paper-sim", ["--method", "proposed", "--iterations", "2"], {"method": "proposed", "iterations": 2}),
    "system": (str(MODELS / "systems" / "paper-sim-python.toml"), ["--iterations", "2"], {"iterations": 2}),
    "signals": (str(MODELS / "systems" / "human-sensor-fmu.toml"), [], {}),
}
TIMESERIES = {"scenario": "timeseries-proposed.csv", "system": "timeseries-proposed.csv", "signals": "timeseries.csv"}


def python_blocks(text: str) -> list[str]:
    return re.findall(r"^```python\n(.*?)^```$", text, flags=re.S | re.M)


@pytest.fixture(scope="module")
def doc():
    """The namespace after running every ```python block of docs/python-api.md in order, from the repository root."""
    blocks = python_blocks(DOC.read_text())
    namespace: dict = {}
    with pytest.MonkeyPatch.context() as mp:
        mp.chdir(ROOT)
        for i, code in enumerate(blocks, 1):
            exec(compile(code, f"{DOC.name}, python block {i}", "exec"), namespace)
    namespace["__blocks__"] = len(blocks)
    return namespace


def test_doc_examples_run(doc):
    assert doc["__blocks__"] == DOC.read_text().count("```python") >= 8  # every block found and run
    assert isinstance(doc["result"], api.Result) and isinstance(doc["fmu"], api.LoadedSystem)


def read_csv(path: Path) -> tuple[list[str], np.ndarray]:
    """Header and values of a time-series CSV, each value parsed by float()."""
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    return rows[0], np.array([[float(v) for v in row] for row in rows[1:]])


def read_jsonl(path: Path) -> list[dict]:
    return [json.loads(line) for line in path.read_text().splitlines()] if path.exists() else []


@pytest.fixture(scope="module", params=list(CASES))
def cli_run(request, tmp_path_factory):
    """(case, the folder `wpl-mbd simulate FILE ... --out DIR` wrote)."""
    case = request.param
    file, args, _ = CASES[case]
    out = tmp_path_factory.mktemp(f"cli-{case}")
    assert main(["simulate", file, *args, "--out", str(out), "--no-progress", "--overwrite"]) == 0
    return case, out


def assert_record_equals_folder(result: api.Result, folder: Path, case: str) -> None:
    columns, rows = read_csv(folder / TIMESERIES[case])
    assert result.columns == columns
    assert len(result) == len(rows) > 100
    for i, name in enumerate(columns):  # exactly: the CSV holds each double's shortest round-trip text
        assert np.array_equal(result[name], rows[:, i]), name
    frame = result.to_pandas()
    assert list(frame.columns) == columns and np.array_equal(frame.to_numpy(), rows)
    metrics = json.loads((folder / "metrics.json").read_text()) if case != "signals" else None
    assert result.metrics == (metrics["methods"][result.method] if metrics else None)
    assert result.iterations == (metrics["methods"][result.method]["iterations"] if metrics else [])
    assert result.records == read_jsonl(folder / f"iterations-{result.method}.jsonl")
    entry = json.loads((folder / "run.json").read_text())["methods"]["signals" if case == "signals" else result.method]
    assert result.error is None and result.steps == entry["steps"]


def test_record_equals_what_simulate_writes(cli_run):
    case, folder = cli_run
    file, _, kwargs = CASES[case]
    result = api.run(file, **kwargs)
    assert result.out is None
    assert (result.method is None) == (case == "signals")
    if case != "signals":
        assert len(result.records) == 2 and [r["iteration"] for r in result.iterations] == [1, 2]
    assert_record_equals_folder(result, folder, case)


def test_out_writes_the_folder_simulate_writes(cli_run, tmp_path):
    case, cli_folder = cli_run
    file, _, kwargs = CASES[case]
    out = tmp_path / "api"
    result = api.run(file, out=out, **kwargs)
    assert result.out == out
    assert sorted(p.name for p in out.iterdir()) == sorted(p.name for p in cli_folder.iterdir())
    assert_record_equals_folder(result, out, case)
    for name in (TIMESERIES[case], f"iterations-{result.method}.jsonl", "metrics.json"):
        if (cli_folder / name).exists():
            assert (out / name).read_bytes() == (cli_folder / name).read_bytes(), name
    ours, theirs = (json.loads((f / "run.json").read_text()) for f in (out, cli_folder))
    assert ours["status"] == theirs["status"] == "finished"
    assert (ours["kind"], ours["config"], ours["config_sha256"]) == (
        theirs["kind"],
        theirs["config"],
        theirs["config_sha256"],
    )
    if case != "signals":  # `wpl-mbd report` rebuilds the folder: the same metrics
        before = (out / "metrics.json").read_bytes()
        assert main(["report", str(out)]) == 0
        assert (out / "metrics.json").read_bytes() == before


def test_analyze_equals_what_analyze_writes(doc, tmp_path):
    # the doc's example analyzes models/paper-experiment.toml; `wpl-mbd analyze` the same file
    assert main(["analyze", str(MODELS / "paper-experiment.toml"), "--out", str(tmp_path)]) in (0, 1)
    written = json.loads((tmp_path / "analysis.json").read_text())
    report = doc["report"]
    assert to_jsonable(report) == written
    assert report["contraction_per_iteration"] == written["contraction_per_iteration"]
    assert report["converges"] is written["converges"] is True
    assert isinstance(report["margins"]["compliant"]["phase_margin_deg"], float)


def test_load_reads_the_files(tmp_path):
    sim = api.load("paper-sim")
    data = tomllib.loads((MODELS / "paper-sim.toml").read_text())
    assert (sim.kind, sim.name, sim.iterations) == (
        "scenario",
        data["scenario"]["name"],
        data["scenario"]["iterations"],
    )
    assert sim.path == MODELS / "paper-sim.toml"
    system = api.load(MODELS / "systems" / "paper-sim-python.toml")
    meta = tomllib.loads((MODELS / "systems" / "paper-sim-python.toml").read_text())["system"]
    assert (system.kind, system.name, system.method, system.has_controller) == (
        "system",
        meta["name"],
        "proposed",
        True,
    )
    assert system.iterations == meta.get("iterations", data["scenario"]["iterations"])
    assert system.scenario is not None and system.scenario.scenario.name == "paper-sim"
    assert set(system.build().system.components) == set(
        tomllib.loads((MODELS / "systems" / "paper-sim-python.toml").read_text())["components"]
    )
    signals = api.load(str(MODELS / "systems" / "human-sensor-fmu.toml"))
    assert (signals.method, signals.iterations, signals.has_controller) == (None, None, False)


def write_changed(source: Path, folder: Path, old: str, new: str) -> Path:
    text = source.read_text()
    assert text.count(old) == 1
    path = folder / source.name
    path.write_text(text.replace(old, new))
    return path


def bad_inputs(tmp_path: Path) -> dict:
    """name: (file, simulate arguments, run() arguments)."""
    string_step = write_changed(MODELS / "paper-sim.toml", tmp_path, "step_s = 0.04", 'step_s = "0.04"')
    fmu_dir = tmp_path / "fmu"
    fmu_dir.mkdir()
    string_stiffness = write_changed(
        MODELS / "systems" / "human-sensor-fmu.toml", fmu_dir, "stiffness_N_per_m = 250.0", 'stiffness_N_per_m = "250"'
    )
    return {
        "string value": (str(string_step), ["--method", "proposed"], {"method": "proposed"}),
        "unknown scenario": ("paper-simm", ["--method", "proposed"], {"method": "proposed"}),
        "component parameter": (str(string_stiffness), [], {}),
        "step budget": (
            "paper-sim",
            ["--method", "proposed", "--max-steps", "10"],
            {"method": "proposed", "max_steps": 10},
        ),
    }


@pytest.mark.parametrize("name", ["string value", "unknown scenario", "component parameter", "step budget"])
def test_bad_input_is_the_commands_error(name, tmp_path, capsys):
    file, args, kwargs = bad_inputs(tmp_path)[name]
    capsys.readouterr()
    assert main(["simulate", file, *args, "--out", str(tmp_path / "out"), "--no-progress"]) == 2
    message = capsys.readouterr().err.strip().removeprefix("error: ")
    with pytest.raises(ConfigError) as exc:
        api.run(file, **kwargs)
    assert str(exc.value) == message
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize(
    ("file", "kwargs", "key", "value"),
    [
        ("paper-sim", {}, "method", None),
        ("paper-sim", {"method": "adma"}, "method", "adma"),
        ("paper-sim", {"method": "proposed", "iterations": 0}, "iterations", 0),
        ("paper-sim", {"method": "proposed", "iterations": 1001}, "iterations", 1001),
        ("paper-sim", {"method": "proposed", "iterations": True}, "iterations", True),
        ("paper-sim", {"method": "proposed", "iterations": 2.0}, "iterations", 2.0),
        ("paper-sim", {"method": "proposed", "max_steps": 0}, "max_steps", 0),
        (str(MODELS / "systems" / "paper-sim-python.toml"), {"method": "adma"}, "method", "adma"),
        (str(MODELS / "systems" / "human-sensor-fmu.toml"), {"method": "proposed"}, "method", "proposed"),
        (str(MODELS / "systems" / "human-sensor-fmu.toml"), {"iterations": 2}, "iterations", 2),
    ],
)
def test_bad_arguments_are_config_errors(file, kwargs, key, value):
    with pytest.raises(ConfigError) as exc:
        api.run(file, **kwargs)
    assert (exc.value.key, exc.value.value) == (key, value)
    assert Path(exc.value.file).name == Path(api.load(file).path).name


def test_a_run_that_stops_early_keeps_its_record_and_warns(tmp_path):
    scenario = write_changed(
        MODELS / "paper-sim.toml", tmp_path, "iteration_timeout_s = 600.0", "iteration_timeout_s = 5.0"
    )
    assert (
        main(["simulate", str(scenario), "--method", "proposed", "--out", str(tmp_path / "cli"), "--no-progress"]) == 1
    )
    with pytest.warns(RuntimeWarning, match="stopped early: ComponentError"):
        result = api.run(scenario, method="proposed")
    written = json.loads((tmp_path / "cli" / "metrics.json").read_text())["methods"]["proposed"]
    assert result.error == written["error"] and "iteration_timeout_s = 5.0" in result.error
    assert result.metrics == written and result.iterations == []
    columns, rows = read_csv(tmp_path / "cli" / "timeseries-proposed.csv")
    assert result.columns == columns and len(rows) > 100
    assert np.array_equal(np.column_stack(list(result.signals.values())), rows)


def test_to_pandas_without_pandas_names_the_package(monkeypatch):
    result = api.Result("x", None, {"time_s": np.zeros(3)}, [], None, 2, None)
    monkeypatch.setitem(sys.modules, "pandas", None)  # import pandas raises ImportError
    with pytest.raises(ImportError, match=r"needs the package 'pandas': pip install pandas"):
        result.to_pandas()


def test_the_package_exports_the_api_without_importing_it():
    code = "import sys, wpl_mbd; print('wpl_mbd.api' in sys.modules)"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, env=env)
    assert out.stdout.strip() == "False"
    assert (wpl_mbd.load, wpl_mbd.run, wpl_mbd.analyze, wpl_mbd.Result) == (api.load, api.run, api.analyze, api.Result)
    with pytest.raises(AttributeError, match="no attribute 'nothing'"):
        wpl_mbd.nothing  # noqa: B018


def test_analyze_of_a_system_file_takes_its_components_values(monkeypatch, tmp_path):
    # the wiring only (the analysis itself is compared with `wpl-mbd analyze` above): the parameters
    # `wpl-mbd analyze SYSTEM` reads from the system's components, the folder kept only when asked for
    import wpl_mbd.analysis.report as report
    from wpl_mbd.analysis.from_system_file import system_analysis_params

    seen = []
    monkeypatch.setattr(
        report, "analyze", lambda params, out: seen.append((params, Path(out), Path(out).is_dir())) or {}
    )
    system = MODELS / "systems" / "paper-sim-python.toml"
    assert api.analyze(system) == {} and api.analyze(api.load(system), out=tmp_path / "kept") == {}
    expected = system_analysis_params(system)[0]
    assert [s[0] for s in seen] == [expected, expected]
    assert seen[0][2] and not seen[0][1].exists()  # a temporary folder, removed
    assert seen[1][1] == tmp_path / "kept"
