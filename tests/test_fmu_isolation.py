"""FMUs that segfault, abort, exit() or hang: without isolation the run folder keeps the samples
flushed before the crash; with ``isolate = true`` the run ends with a ComponentError naming the
component, the FMI call and the time, and a complete record."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from fault_fmus import build_fault_fmu, system_file

from wpl_mbd.assembly import load_system
from wpl_mbd.cli import main
from wpl_mbd.errors import ConfigError
from wpl_mbd.runs import read_timeseries

ROOT = Path(__file__).resolve().parents[1]
H = 0.01  # isolated runs: step (s), fault at 0.5 s, stop at 1 s


@pytest.fixture(scope="module")
def fault_dir(tmp_path_factory):
    d = tmp_path_factory.mktemp("faults")
    for fault in ("segv", "abort", "exit", "hang"):
        build_fault_fmu(d, fault)
    return d


def _expected_y(n: int, h: float) -> np.ndarray:
    """y at the communication points 0, h, ... (n of them): the FMU's time, t + h of its last step."""
    t = np.arange(n) * h  # the master's t = steps * h
    y = np.empty(n)
    y[0] = 0.0
    y[1:] = t[:-1] + h
    return y


@pytest.mark.parametrize(
    "fault, what",
    [
        ("segv", "the FMU's process was killed by signal SIGSEGV"),
        ("abort", "the FMU's process was killed by signal SIGABRT"),
        ("exit", "the FMU's process exited with status 3"),
        ("hang", "did not return within step_timeout_s = {timeout:g} s; its process was killed"),
    ],
)
def test_an_isolated_fmu_fault_is_a_component_error_with_a_complete_record(
    fault_dir, tmp_path, capsys, pace, fault, what
):
    # every step before the fault is a pipe round trip to the FMU's process: the timeout must not
    # catch one of those on a loaded machine, so it is 0.5 s or twice the measured pace
    timeout = max(0.5, round(2 * pace, 1))
    path = system_file(tmp_path, fault_dir / f"fault_{fault}.fmu", 0.5, H, 1.0, isolate=True, step_timeout_s=timeout)
    out = tmp_path / "out"
    assert main(["simulate", str(path), "--out", str(out)]) == 1
    err = capsys.readouterr().err.strip()
    expected = f"component 'f' at t = 0.5 s: fmi2DoStep: {what.format(timeout=timeout)}"
    assert len(err.splitlines()) == 1 and expected in err, err
    manifest = json.loads((out / "run.json").read_text())
    assert manifest["status"] == "failed" and expected in manifest["error"]
    columns, rows = read_timeseries(out / "timeseries.csv")
    assert columns == ["time_s", "f.y"]
    n = 51  # t = 0, 0.01, ..., 0.5: every communication point before the failing step
    np.testing.assert_allclose(rows[:, 0], np.arange(n) * H, rtol=0, atol=1e-12)
    np.testing.assert_allclose(rows[:, 1], _expected_y(n, H), rtol=0, atol=1e-12)


def test_an_isolated_fmu_gives_the_same_record_as_in_process(tmp_path):
    sensor = ROOT / "models" / "systems" / "human-sensor-fmu.toml"
    text = sensor.read_text().replace("stop_time_s = 10.0", "stop_time_s = 0.2")
    plain = tmp_path / "plain.toml"
    plain.write_text(text)
    isolated = tmp_path / "isolated.toml"
    isolated.write_text(
        text.replace('model = "msd_human"', 'model = "msd_human"\nisolate = true').replace(
            'model = "ft_sensor"', 'model = "ft_sensor"\nisolate = true\nstep_timeout_s = 30.0'
        )
    )
    a, b = load_system(plain).run(), load_system(isolated).run()
    assert a.error is None and b.error is None and len(a.recorder) == 201
    assert type(load_system(isolated).system.components["human"]).__name__ == "IsolatedFmu"
    np.testing.assert_array_equal(a.recorder.as_array(), b.recorder.as_array())


@pytest.mark.parametrize("fault, code", [("segv", -signal.SIGSEGV), ("exit", 3)])
def test_without_isolation_a_crash_kills_the_run_but_the_folder_keeps_every_sample_before_it(
    fault_dir, tmp_path, pace, fault, code
):
    h, fail = 0.001, 6.0
    path = system_file(tmp_path, fault_dir / f"fault_{fault}.fmu", fail, h, 10.0)
    out = tmp_path / "out"
    proc = subprocess.run(
        [sys.executable, "-m", "wpl_mbd.cli", "simulate", str(path), "--out", str(out)],
        env={**os.environ, "PYTHONPATH": str(ROOT)},
        capture_output=True,
        text=True,
        timeout=200 * pace,  # a bound of the machine's measured pace (about 100 s when idle)
    )
    assert proc.returncode == code
    assert json.loads((out / "run.json").read_text())["status"] == "running"
    before = int(round(fail / h)) + 1  # rows recorded before the crash: t = 0, h, ..., 6 s
    _, rows = read_timeseries(out / "timeseries.csv")  # the CSV's lines, then the rows only handed to the OS
    assert len(rows) == before
    np.testing.assert_allclose(rows[:, 1], _expected_y(len(rows), h), rtol=0, atol=1e-9)
    assert (out / "timeseries.csv.unflushed").is_file()
    assert main(["report", str(out)]) == 3  # unfinished (crashed); an FMU-only run: the time series is its result
    assert not (out / "timeseries.csv.unflushed").exists()  # report moved those rows into the CSV
    lines = (out / "timeseries.csv").read_text().splitlines()
    assert len(lines) == 1 + before and lines[-1].startswith("6,")


def test_without_isolation_sigterm_still_stops_a_run_stuck_in_a_hanging_fmu(fault_dir, tmp_path, pace):
    h, fail = 0.001, 5.0
    path = system_file(tmp_path, fault_dir / "fault_hang.fmu", fail, h, 10.0)
    out = tmp_path / "out"
    proc = subprocess.Popen(
        [sys.executable, "-m", "wpl_mbd.cli", "simulate", str(path), "--out", str(out)],
        env={**os.environ, "PYTHONPATH": str(ROOT)},
        stderr=subprocess.PIPE,
        text=True,
    )
    for line in proc.stderr:  # the FMU says when it starts to hang
        if "fault_hang: hanging" in line:
            break
    proc.send_signal(signal.SIGTERM)
    err = proc.stderr.read()
    assert proc.wait(timeout=100 * pace) == 128 + signal.SIGTERM
    assert "interrupted (SIGTERM) while a component's call did not return" in err and "Traceback" not in err
    manifest = json.loads((out / "run.json").read_text())
    assert manifest["status"] == "interrupted" and "stuck in native code" in manifest["error"]
    _, rows = read_timeseries(out / "timeseries.csv")
    n = int(round(fail / h)) + 1  # every sample before the hanging step, the buffer included
    assert len(rows) == n
    np.testing.assert_allclose(rows[:, 1], _expected_y(n, h), rtol=0, atol=1e-9)


def test_ctrl_c_stops_a_run_whose_isolated_fmu_hangs_without_a_timeout(fault_dir, tmp_path, pace):
    path = system_file(tmp_path, fault_dir / "fault_hang.fmu", 0.5, H, 1.0, isolate=True)
    out = tmp_path / "out"
    proc = subprocess.Popen(
        [sys.executable, "-m", "wpl_mbd.cli", "simulate", str(path), "--out", str(out)],
        env={**os.environ, "PYTHONPATH": str(ROOT)},
        stderr=subprocess.PIPE,
        text=True,
    )
    for line in proc.stderr:  # the child says when it starts to hang
        if "fault_hang: hanging" in line:
            break
    proc.send_signal(signal.SIGINT)
    err = proc.stderr.read()
    assert proc.wait(timeout=100 * pace) == 1 and "error: interrupted (SIGINT)" in err and "Traceback" not in err
    assert json.loads((out / "run.json").read_text())["status"] == "interrupted"
    _, rows = read_timeseries(out / "timeseries.csv")
    np.testing.assert_allclose(rows[:, 1], _expected_y(51, H), rtol=0, atol=1e-12)


def test_isolation_options_are_checked(tmp_path, fault_dir):
    path = system_file(tmp_path, fault_dir / "fault_segv.fmu", 0.5, H, 1.0, isolate=False, step_timeout_s=1.0)
    with pytest.raises(ConfigError, match="step_timeout_s needs isolate = true"):
        load_system(path)
    bad = path.read_text().replace("step_timeout_s = 1.0", "isolate = true\nstep_timeout_s = -1.0")
    path.write_text(bad)
    with pytest.raises(ConfigError, match=r"components\.f\.step_timeout_s = -1\.0"):
        load_system(path)
    path.write_text(bad.replace("isolate = true", 'isolate = "yes"').replace("-1.0", "1.0"))
    with pytest.raises(ConfigError, match=r"components\.f\.isolate = 'yes'"):
        load_system(path)
