"""Run folders: streamed records read back whole after SIGINT, SIGTERM and SIGKILL of a real
`wpl-mbd simulate` process, `report` rebuilding them, one run per folder, atomic results."""

from __future__ import annotations

import json
import os
import resource
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from wpl_mbd.assembly import run_method
from wpl_mbd.cli import main
from wpl_mbd.config import load_scenario, models_dir
from wpl_mbd.errors import OutputError
from wpl_mbd.report.metrics import method_metrics
from wpl_mbd.runs import Interrupted, RunFolder, deferred_interrupts, read_timeseries
from wpl_mbd.runs.stream import MAX_ROWS, TimeseriesWriter

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def long_scenario(tmp_path_factory):
    """paper-sim with 1000 iterations (about 570 steps each after the first): a run to stop mid-way."""
    text = (models_dir() / "paper-sim.toml").read_text()
    assert "iterations = 8\n" in text and "iteration_timeout_s = 600.0" in text
    path = tmp_path_factory.mktemp("long") / "long.toml"
    path.write_text(
        text.replace("iterations = 8\n", "iterations = 1000\n").replace(
            "iteration_timeout_s = 600.0", "iteration_timeout_s = 60.0"
        )
    )
    return path


def _start(scenario: Path, out: Path, **kw) -> subprocess.Popen:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.Popen(
        [
            sys.executable,
            "-m",
            "wpl_mbd.cli",
            "simulate",
            str(scenario),
            "--method",
            "proposed",
            "--out",
            str(out),
            "--no-progress",
        ],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        **kw,
    )


def _wait_for_iterations(proc: subprocess.Popen, out: Path, n: int) -> None:
    """Until ``n`` iteration records are on disk (the process must still be running)."""
    path = out / "iterations-proposed.jsonl"
    while not (path.is_file() and path.read_text().count("\n") >= n):
        assert proc.poll() is None, proc.communicate()
        time.sleep(0.02)


def _reference(scenario_path: Path, iterations: int):
    """The same run, uninterrupted and in memory, for ``iterations`` iterations."""
    scenario = load_scenario(scenario_path)
    scenario = scenario.model_copy(update={"scenario": scenario.scenario.model_copy(update={"iterations": iterations})})
    run = run_method(scenario, "proposed")
    assert run.error is None
    return run, method_metrics(scenario, run)


def _check_record_against_reference(out: Path, scenario_path: Path) -> tuple[int, list[dict]]:
    """Every streamed row equals the uninterrupted run's row; every recorded iteration's metrics too."""
    columns, rows = read_timeseries(out / "timeseries-proposed.csv")
    records = [json.loads(line) for line in (out / "iterations-proposed.jsonl").read_text().splitlines()]
    k = len(records)
    ref, ref_metrics = _reference(scenario_path, k + 2)
    assert columns == ref.recorder.columns
    assert 0 < len(rows) < len(ref.recorder)
    np.testing.assert_array_equal(rows, ref.recorder.as_array()[: len(rows)])  # exact: the text round-trips
    assert [r["iteration"] for r in records] == list(range(1, k + 1))
    for r, ref_r in zip(records, ref.records):
        assert r["t_end_s"] == ref_r.t_end_s and r["force_function_N"] == ref_r.summary.force_function_N
    # every sample of the recorded iterations was flushed before their records
    assert rows[-1, 0] >= records[-1]["t_end_s"]
    return k, ref_metrics["iterations"][:k]


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_interrupt_keeps_the_whole_record_and_report_rebuilds_the_same_metrics(
    long_scenario, tmp_path, sig, capsys, pace
):
    out = tmp_path / "run"
    proc = _start(long_scenario, out)
    _wait_for_iterations(proc, out, 3)
    if sig == signal.SIGTERM:  # while it runs, a second run into its folder is refused, naming the first
        assert main(["simulate", str(long_scenario), "--method", "proposed", "--out", str(out), "--no-progress"]) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and f"is in use by another run: pid {proc.pid}" in err
        assert "--out" in err and "wpl-mbd simulate" in err
    proc.send_signal(sig)
    stdout, stderr = proc.communicate(timeout=200 * pace)  # a bound of the measured pace (about 100 s when idle)
    assert proc.returncode == 1, stderr
    assert f"stopped early: interrupted ({sig.name})" in stderr and "Traceback" not in stderr
    manifest = json.loads((out / "run.json").read_text())
    assert manifest["status"] == "interrupted" and manifest["error"] == f"interrupted ({sig.name})"
    assert not (out / ".wpl-mbd.lock").exists()
    k, expected = _check_record_against_reference(out, long_scenario)
    written = json.loads((out / "metrics.json").read_text())
    assert written["run"] == {"status": "interrupted", "unfinished": False}
    assert written["methods"]["proposed"]["iterations"] == expected
    assert (out / "fig4-paths.png").read_bytes()[:4] == b"\x89PNG"
    (out / "metrics.json").unlink()
    (out / "fig4-paths.png").unlink()
    assert main(["report", str(out)]) == 1  # the run stopped early: report exits as the run did
    assert json.loads((out / "metrics.json").read_text()) == written
    assert (out / "fig4-paths.png").read_bytes()[:4] == b"\x89PNG"


def test_sigkill_leaves_a_readable_record_that_report_marks_unfinished(long_scenario, tmp_path, capsys, pace):
    out = tmp_path / "run"
    proc = _start(long_scenario, out)
    _wait_for_iterations(proc, out, 3)
    proc.kill()
    proc.communicate(timeout=100 * pace)
    assert proc.returncode == -signal.SIGKILL
    manifest = json.loads((out / "run.json").read_text())
    assert manifest["status"] == "running" and manifest["command"][:2] == ["wpl-mbd", "simulate"]
    assert manifest["config"]["scenario"]["scenario"]["iterations"] == 1000
    assert len(manifest["config_sha256"]) == 64 and manifest["versions"]["numpy"] == np.__version__
    assert not (out / "metrics.json").exists()
    k, expected = _check_record_against_reference(out, long_scenario)
    assert main(["report", str(out)]) == 3  # rebuilt, and unfinished
    assert "unfinished run" in capsys.readouterr().err
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["run"]["status"] == "running" and metrics["run"]["unfinished"] is True
    m = metrics["methods"]["proposed"]
    assert m["iterations"] == expected and m["error"].startswith("unfinished")
    # a new run into that folder is refused (it holds the killed run's files) unless --overwrite
    assert (
        main(
            [
                "simulate",
                str(long_scenario),
                "--method",
                "proposed",
                "--out",
                str(out),
                "--iterations",
                "2",
                "--no-progress",
            ]
        )
        == 2
    )
    assert "status running when its process ended" in capsys.readouterr().err


def test_report_of_a_system_run_rewrites_nothing_it_recorded(tmp_path):
    out = tmp_path / "out"
    assert (
        main(
            [
                "simulate",
                str(models_dir() / "systems" / "paper-sim-python.toml"),
                "--out",
                str(out),
                "--iterations",
                "2",
                "--no-progress",
            ]
        )
        == 0
    )
    recorded = {p.name: p.read_bytes() for p in out.iterdir() if p.suffix in (".csv", ".jsonl", ".json", ".md")}
    assert {"timeseries-proposed.csv", "iterations-proposed.jsonl", "metrics.json", "table2-periods.md"} <= set(
        recorded
    )
    assert main(["report", str(out)]) == 0
    for name, data in recorded.items():
        if name != "run.json":
            assert (out / name).read_bytes() == data, name


def test_a_reused_folder_is_refused_unless_overwrite_which_removes_the_files_its_run_json_lists(tmp_path, capsys):
    scenario = str(models_dir() / "paper-sim.toml")
    out = tmp_path / "out"
    args = ["simulate", scenario, "--method", "adam", "--out", str(out), "--no-progress"]
    assert main([*args, "--iterations", "3"]) == 0
    written = {p.relative_to(out).as_posix() for p in out.rglob("*") if p.is_file()}
    assert "fig5b-force-iteration3.png" in written  # drawn from a third iteration on
    assert set(json.loads((out / "run.json").read_text())["files"]) == written  # every file it wrote, no other
    assert main([*args, "--iterations", "1"]) == 2
    err = capsys.readouterr().err
    assert "holds another run's files" in err and "--overwrite" in err and "status finished" in err
    assert {p.relative_to(out).as_posix() for p in out.rglob("*") if p.is_file()} == written
    assert main([*args, "--iterations", "1", "--overwrite"]) == 0
    assert "cleared" in capsys.readouterr().err
    assert not (out / "fig5b-force-iteration3.png").exists()  # the first run's, listed in its run.json
    assert json.loads((out / "metrics.json").read_text())["methods"].keys() == {"adam"}
    manifest = json.loads((out / "run.json").read_text())
    assert set(manifest["outputs"]) == {p.name for p in out.iterdir()}
    assert set(manifest["files"]) == {p.relative_to(out).as_posix() for p in out.rglob("*") if p.is_file()}


def test_the_default_folder_is_replaced_by_a_rerun(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    args = ["simulate", str(models_dir() / "paper-sim.toml"), "--method", "ilc", "--no-progress"]
    assert main([*args, "--iterations", "3"]) == 0
    default = tmp_path / "results" / "paper-sim-ilc"
    first = json.loads((default / "run.json").read_text())["started_utc"]
    assert (default / "fig5b-force-iteration3.png").is_file()
    assert main([*args, "--iterations", "1"]) == 0
    assert "cleared" in capsys.readouterr().err
    assert not (default / "fig5b-force-iteration3.png").exists()  # one iteration: no Fig. 5b
    assert json.loads((default / "run.json").read_text())["started_utc"] >= first


def test_out_that_is_a_file_is_one_line_before_any_work(tmp_path, capsys):
    afile = tmp_path / "taken"
    afile.write_text("x")
    scenario = str(models_dir() / "paper-sim.toml")
    cases = [
        ["simulate", scenario, "--method", "adam", "--out", str(afile)],
        ["reproduce", "paper-sim", "--out", str(afile)],
        ["build-fmus", "spring_human", "--out", str(afile)],
        ["export-ssp", str(models_dir() / "systems" / "human-sensor-fmu.toml"), "--out", str(tmp_path)],
        ["export-ssp", str(models_dir() / "systems" / "human-sensor-fmu.toml"), "--out", str(afile / "x.ssp")],
    ]
    for args in cases:
        assert main(args) == 2, args
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and err.startswith("error: ") and str(tmp_path) in err, err
    assert afile.read_text() == "x"


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into read-only folders")
def test_read_only_out_is_one_line_before_any_work(tmp_path, capsys):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o500)
    sensor = str(models_dir() / "systems" / "human-sensor-fmu.toml")
    try:
        for args, text in (
            (
                ["simulate", str(models_dir() / "paper-sim.toml"), "--method", "adam", "--out", str(ro)],
                "is not writable",
            ),
            (
                ["simulate", str(models_dir() / "paper-sim.toml"), "--method", "adam", "--out", str(ro / "new")],
                "cannot create output folder",
            ),
            (["build-fmus", "spring_human", "--out", str(ro)], "cannot write there"),
            (["export-ssp", sensor, "--out", str(ro / "x.ssp")], "cannot write there"),
        ):
            assert main(args) == 2, args
            err = capsys.readouterr().err.strip()
            assert len(err.splitlines()) == 1 and text in err and "Permission denied" in err, err
        assert list(ro.iterdir()) == []
    finally:
        ro.chmod(0o700)


def test_no_room_for_the_estimated_output_is_refused_before_work(tmp_path):
    import shutil

    free = shutil.disk_usage(tmp_path).free
    with pytest.raises(OutputError, match=r"may write up to .* \(estimate\) but only .* are free"):
        RunFolder.claim(tmp_path / "x", ["test"], estimate_bytes=2 * free + 10**9)
    with RunFolder.claim(tmp_path / "x", ["test"], estimate_bytes=1000):  # the lock was released
        pass


def test_a_file_size_limit_mid_run_fails_the_run_with_its_record_whole(tmp_path, pace):
    """A full disk, as RLIMIT_FSIZE gives it (EFBIG): the run fails with one line, whole lines kept."""
    out = tmp_path / "out"
    limit = 300_000

    def small_files():
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))

    proc = _start(models_dir() / "paper-sim.toml", out, preexec_fn=small_files)
    _, stderr = proc.communicate(timeout=200 * pace)
    assert proc.returncode == 1 and "Traceback" not in stderr
    (line,) = stderr.strip().splitlines()  # one line, naming the file that hit the limit: the time series
    assert f"cannot write {out / 'timeseries-proposed.csv'}" in line and "File too large" in line
    assert "run.json" not in line
    manifest = json.loads((out / "run.json").read_text())
    assert manifest["status"] == "failed" and "File too large" in manifest["error"]
    assert {p.name for p in out.iterdir() if p.name != ".wpl-mbd.lock"} <= set(manifest["files"])
    columns, rows = read_timeseries(out / "timeseries-proposed.csv")
    assert (out / "timeseries-proposed.csv").stat().st_size <= limit
    ref, _ = _reference(models_dir() / "paper-sim.toml", 8)
    assert len(rows) > 0
    np.testing.assert_array_equal(rows, ref.recorder.as_array()[: len(rows)])
    json.loads((out / "metrics.json").read_text())  # small files still fit: a valid metrics.json


def test_a_second_interrupt_during_the_final_write_waits_for_the_write(tmp_path, monkeypatch, capsys):
    """A real SIGINT sent to this process while Fig. 4 is drawn: every result file is still written."""
    from wpl_mbd.report import figures

    draw = figures.fig4_paths

    def interrupted_drawing(*args):
        os.kill(os.getpid(), signal.SIGINT)
        return draw(*args)

    monkeypatch.setattr(figures, "fig4_paths", interrupted_drawing)
    out = tmp_path / "out"
    args = [
        "simulate",
        str(models_dir() / "paper-sim.toml"),
        "--method",
        "proposed",
        "--out",
        str(out),
        "--iterations",
        "3",
        "--no-progress",
    ]
    assert main(args) == 130
    assert "SIGINT received while writing the results" in capsys.readouterr().err
    for name in ("fig4-paths.png", "fig5a-force-function.png", "fig5b-force-iteration3.png"):
        assert (out / name).read_bytes()[:4] == b"\x89PNG"
    assert len(json.loads((out / "metrics.json").read_text())["methods"]["proposed"]["iterations"]) == 3
    assert json.loads((out / "run.json").read_text())["status"] == "finished"


def test_deferred_interrupts_hold_a_real_signal_until_the_block_ends():
    done = []
    with pytest.raises(Interrupted) as info:
        with deferred_interrupts():
            os.kill(os.getpid(), signal.SIGTERM)
            done.append("after the signal")
    assert done == ["after the signal"] and info.value.signal_name == "SIGTERM"


def test_timeseries_reader_drops_a_torn_last_line_and_keeps_exact_values(tmp_path):
    path = tmp_path / "t.csv"
    values = [[0.1, -0.0, 1e-300], [5e-324, float("inf"), float("nan")], [1 / 3, 2.0, -7.25]]
    w = TimeseriesWriter(path, ["time_s", "a.x", "b.y"])
    for row in values:
        w.append(list(row))
    w.flush()
    with open(path, "ab") as fh:
        fh.write(b"0.25,1.5")  # a write cut short by a kill
    columns, rows = read_timeseries(path)
    assert columns == ["time_s", "a.x", "b.y"]
    np.testing.assert_array_equal(rows, np.array(values))
    assert np.signbit(rows[0, 1])
    w.close()


def test_the_writer_keeps_at_most_max_rows_in_memory(tmp_path):
    path = tmp_path / "t.csv"
    w = TimeseriesWriter(path, ["time_s"], flush_s=1e9, max_rows=10)
    for k in range(25):
        w.append([float(k)])
        assert len(w._buffer) < 10 and w.rows == 10 * ((k + 1) // 10)
    assert len(path.read_text().splitlines()) == 1 + 20  # two full buffers in the CSV, five rows waiting
    assert len(read_timeseries(path)[1]) == 25  # ... which the reader finds in the unflushed rows
    w.close()
    assert read_timeseries(path)[1][:, 0].tolist() == list(map(float, range(25)))
    assert MAX_ROWS >= 1000


def test_an_interrupt_during_a_flush_waits_until_the_rows_are_in_the_file(tmp_path, monkeypatch):
    """A real SIGINT arriving while the buffer is written: no row is lost between buffer and file."""
    from wpl_mbd.runs import interrupts_as_exceptions, stream

    lines = stream._csv_lines

    def interrupted_lines(array):
        os.kill(os.getpid(), signal.SIGINT)
        return lines(array)

    monkeypatch.setattr(stream, "_csv_lines", interrupted_lines)
    w = TimeseriesWriter(tmp_path / "t.csv", ["time_s"], flush_s=1e9, max_rows=3)
    with pytest.raises(Interrupted):
        with interrupts_as_exceptions():
            for k in range(5):
                w.append([float(k)])
    assert w.rows == 3 and read_timeseries(tmp_path / "t.csv")[1][:, 0].tolist() == [0.0, 1.0, 2.0]
    w.close()
