"""`wpl-mbd report DIR` on damaged, foreign and unfinished folders (issue 20, item 5): every case ends in
one line naming the file (and the line in it) with exit status 2, what a kill leaves (a cut last line of
the time series or of the iteration records) still reads, and the exit status tells how the run ended:
0 finished, 1 stopped early (interrupted, failed), 3 unfinished (killed or crashed: a real SIGKILL)."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest

from wpl_mbd.cli import main
from wpl_mbd.config import models_dir
from wpl_mbd.runs.folder import LOCK

ROOT = Path(__file__).resolve().parents[1]
RULE_ROW = (
    "each line after the header is one row of numbers (nan, inf allowed), only a last line cut by a kill is left out"
)
RULE_HEADER = "a time series' header is time_s, then one column per recorded output, each named once"
RULE_JSONL = "each line is one JSON object, only a last line cut by a kill is left out"
RECORD_KEYS = (
    "iteration, waypoints_added, waypoints_moved, t_start_s, t_end_s, force_function_N, waypoints, waypoints_star, "
    "forces, next_waypoints"
)
UNFINISHED = (
    "warning: {run} holds an unfinished run (its process ended while running: killed or crashed); metrics.json, "
    "the figures and tables cover what it recorded up to its last flush (marked unfinished)"
)


def _tiny_scenario(folder: Path, iterations: int) -> Path:
    """paper-sim on a sixth of its path with 6 waypoints: an iteration takes a fraction of a second."""
    text = (models_dir() / "paper-sim.toml").read_text()
    for old, new in (
        ('name = "paper-sim"', 'name = "tiny"'),
        ("x_end_m = -0.1", "x_end_m = -0.6"),
        ("end_m = [-0.1, 0.44, 0.0]", "end_m = [-0.6, 0.44, 0.0]"),
        ("count = 31", "count = 6"),
        ("iterations = 8\n", f"iterations = {iterations}\n"),
    ):
        assert old in text
        text = text.replace(old, new)
    path = folder / f"tiny-{iterations}.toml"
    path.write_text(text)
    return path


@pytest.fixture(scope="module")
def finished(tmp_path_factory) -> Path:
    """A finished run folder of method adam, two iterations (copied by each test before it is damaged)."""
    base = tmp_path_factory.mktemp("finished")
    out = base / "run"
    scenario = _tiny_scenario(base, 2)
    assert main(["simulate", str(scenario), "--method", "adam", "--out", str(out), "--no-progress"]) == 0
    return out


# ------------------------------------------------------------------------------------------ damage
def _edit_manifest(run: Path, change) -> None:
    data = json.loads((run / "run.json").read_text())
    change(data)
    (run / "run.json").write_text(json.dumps(data, indent=2))


def _replace_line(path: Path, number: int, new: str) -> None:
    """Line ``number`` (from 1) of ``path`` becomes ``new``."""
    lines = path.read_text().split("\n")
    lines[number - 1] = new
    path.write_text("\n".join(lines))


def _cut_manifest(run: Path) -> str:
    """run.json cut in the middle (as a copy cut short would be); the JSON error's place, as json says it."""
    text = (run / "run.json").read_text()
    cut = text[: text.index('"kind"')]
    (run / "run.json").write_text(cut)
    line, column = cut.count("\n") + 1, len(cut) - cut.rfind("\n")
    return f"Expecting property name enclosed in double quotes: line {line} column {column} (char {len(cut)})"


def _cut_last_line(path: Path, keep: int) -> None:
    """``path`` ends in a line cut after ``keep`` of its bytes, as a kill during a write leaves it."""
    data = path.read_bytes()
    start = data.rstrip(b"\n").rfind(b"\n") + 1
    path.write_bytes(data[: start + keep])


TS, IT = "timeseries-adam.csv", "iterations-adam.jsonl"

# (id, damage(run) -> text for the expected line or None, expected stderr line, exit status)
CASES = [
    (
        "foreign run.json",
        lambda r: (r / "run.json").write_text(json.dumps({"name": "another tool", "files": ["src/main.c"]})),
        'error: {run}/run.json: not a wpl-mbd run.json (no "format": "wpl-mbd run 1")',
        2,
    ),
    (
        "empty run.json",
        lambda r: (r / "run.json").write_bytes(b""),
        "error: {run}/run.json: not a wpl-mbd run.json (empty)",
        2,
    ),
    (
        "cut run.json",
        _cut_manifest,
        "error: {run}/run.json: not a wpl-mbd run.json (not JSON, e.g. cut: {x})",
        2,
    ),
    (
        "list-shaped run.json",
        lambda r: (r / "run.json").write_text("[1, 2]\n"),
        "error: {run}/run.json: not a wpl-mbd run.json (a JSON list, not an object)",
        2,
    ),
    (
        "non-UTF-8 run.json",
        lambda r: (r / "run.json").write_bytes(b'\xff\xfe{"format": "wpl-mbd run 1"}'),
        "error: {run}/run.json: not a wpl-mbd run.json (not UTF-8 text)",
        2,
    ),
    (
        "run.json lists ../",
        lambda r: _edit_manifest(r, lambda d: d["files"].append("../victim.txt")),
        "error: {run}/run.json: lists '../victim.txt', a path outside its folder",
        2,
    ),
    (
        "run.json names an absolute time series",
        lambda r: _edit_manifest(r, lambda d: d["methods"]["adam"].update(timeseries="/etc/passwd")),
        "error: {run}/run.json: lists '/etc/passwd' (methods ... timeseries), a path outside its folder",
        2,
    ),
    (
        "run.json's config is not a scenario",
        lambda r: _edit_manifest(r, lambda d: d["config"]["scenario"]["path"].update(kind="spiral")),
        "error: {run}/run.json: its \"config\" holds no valid scenario (path.kind: Input should be 'sinusoid'); "
        "nothing to rebuild from",
        2,
    ),
    (
        "missing time series",
        lambda r: (r / TS).unlink(),
        f"error: {{run}}/{TS}: missing (run.json lists it as method adam's time series; nothing to rebuild from)",
        2,
    ),
    (
        "empty time series",
        lambda r: (r / TS).write_bytes(b""),
        f"error: {{run}}/{TS}: no header line (an empty or torn time series)",
        2,
    ),
    (
        "garbage line in the time series",
        lambda r: _replace_line(r / TS, 51, "garbage!!"),
        f"error: {{run}}/{TS}, line 51: 'garbage!!' has 1 field where the header has 19; {RULE_ROW}",
        2,
    ),
    (
        "non-numeric cell",
        lambda r: _replace_line(r / TS, 60, "abc," + (r / TS).read_text().split("\n")[59].split(",", 1)[1]),
        f"error: {{run}}/{TS}, line 60, column time_s: 'abc' is not a number; {RULE_ROW}",
        2,
    ),
    (
        "empty cell (not nan)",
        lambda r: _replace_line(r / TS, 3, (r / TS).read_text().split("\n")[2].rsplit(",", 1)[0] + ","),
        f"error: {{run}}/{TS}, line 3, column human.force_z_N: '' is not a number; {RULE_ROW}",
        2,
    ),
    (
        "wrong header",
        lambda r: _replace_line(r / TS, 1, "foo,bar"),
        f"error: {{run}}/{TS}, line 1: header 'foo,bar' does not begin with time_s; {RULE_HEADER}",
        2,
    ),
    (
        "header without a column run.json names",
        lambda r: _replace_line(r / TS, 1, (r / TS).read_text().split("\n")[0].replace("robot.pos_x_m", "robot.px")),
        f"error: {{run}}/{TS}, line 1: no column robot.pos_x_m in the header (run.json names it in method adam's "
        "position_columns)",
        2,
    ),
    (
        "binary time series",
        lambda r: (r / TS).write_bytes(bytes(range(128, 256)) + b"\n0,1\n"),
        f"error: {{run}}/{TS}, line 1: the header is not UTF-8 text; {RULE_HEADER}",
        2,
    ),
    (
        "garbage line in the iteration records",
        lambda r: _replace_line(r / IT, 1, "{garbage"),
        f"error: {{run}}/{IT}, line 1: not JSON: Expecting property name enclosed in double quotes at column 2; "
        f"{RULE_JSONL}",
        2,
    ),
    (
        "non-UTF-8 iteration record",
        lambda r: (r / IT).write_bytes(b"\xff\n" + (r / IT).read_bytes()),
        f"error: {{run}}/{IT}, line 1: not UTF-8 text; {RULE_JSONL}",
        2,
    ),
    (
        "list-shaped iteration record",
        lambda r: _replace_line(r / IT, 2, "[1, 2]"),
        f"error: {{run}}/{IT}, line 2: a JSON array, not an object; {RULE_JSONL}",
        2,
    ),
    (
        "iteration record without a key",
        lambda r: _replace_line(r / IT, 2, '{"iteration": 2}'),
        f'error: {{run}}/{IT}, line 2: not an iteration record: no "waypoints_added"; a record has {RECORD_KEYS}',
        2,
    ),
    (
        "missing iteration records",
        lambda r: (r / IT).unlink(),
        f"error: {{run}}/{IT}: missing (run.json lists it as method adam's iteration records)",
        2,
    ),
    ("cut last line of the time series", lambda r: _cut_last_line(r / TS, 7), None, 0),
    ("cut last line of the iteration records", lambda r: _cut_last_line(r / IT, 100), None, 0),
    (
        "a folder that is not a run folder",
        lambda r: (r / "run.json").rename(r / "notes.json"),
        "error: {run}: not a wpl-mbd run folder (no run.json in it)",
        2,
    ),
    (
        "a file where the folder should be",
        lambda r: (shutil.rmtree(r), r.write_text("not a folder\n")),
        "error: {run}: not a wpl-mbd run folder (not a folder)",
        2,
    ),
    ("no such folder", shutil.rmtree, "error: {run}: not a wpl-mbd run folder (no such folder)", 2),
    (
        "unfinished run (run.json still running)",
        lambda r: _edit_manifest(r, lambda d: d.update(status="running")),
        UNFINISHED,
        3,
    ),
    (
        "killed before its first sample",
        lambda r: (_edit_manifest(r, lambda d: d.update(status="running", methods={})), (r / "metrics.json").unlink()),
        "warning: {run} holds an unfinished run (its process ended while running: killed or crashed); it recorded "
        "no sample: nothing to rebuild",
        3,
    ),
    (
        "interrupted run",
        lambda r: _edit_manifest(
            r,
            lambda d: (
                d.update(status="interrupted", error="interrupted (SIGINT)"),
                d["methods"]["adam"].update(error="interrupted (SIGINT)"),
            ),
        ),
        "error: method adam stopped early: interrupted (SIGINT)",
        1,
    ),
]


def _files(folder: Path) -> dict[str, bytes]:
    if not folder.is_dir():
        return {}
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


@pytest.mark.parametrize(("damage", "line", "code"), [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_report_of_a_damaged_folder_ends_in_one_line_and_its_exit_status(
    finished, tmp_path, capsys, damage, line, code
):
    run = tmp_path / "run"
    shutil.copytree(finished, run)
    x = damage(run)
    before = _files(run)
    assert main(["report", str(run)]) == code
    err = capsys.readouterr().err
    if line is None:
        assert err == ""
    else:
        assert err == line.format(run=run, x=x) + "\n"
    assert not (run / LOCK).exists()
    if code == 2:  # refused: nothing written, nothing removed
        assert _files(run) == before
    elif json.loads((run / "run.json").read_text())["methods"]:  # rebuilt, marked as the run ended
        metrics = json.loads((run / "metrics.json").read_text())
        status = json.loads((run / "run.json").read_text())["status"]
        assert metrics["run"]["status"] == status and metrics["run"]["unfinished"] is (status == "running")
    else:  # nothing recorded, nothing written
        assert not (run / "metrics.json").exists()


# ------------------------------------------------------------------------------------ a real kill
def test_a_killed_run_reports_with_the_unfinished_status(tmp_path, capsys):
    """SIGKILL of a real `wpl-mbd simulate` once it has recorded two iterations (its own records, read
    from its folder, not a wall-clock wait): report rebuilds what it recorded and exits 3."""
    scenario = _tiny_scenario(tmp_path, 1000)
    run = tmp_path / "killed"
    proc = subprocess.Popen(
        [sys.executable, "-m", "wpl_mbd.cli", "simulate", str(scenario), "--method", "adam", "--out", str(run)]
        + ["--no-progress"],
        env={**os.environ, "PYTHONPATH": str(ROOT)},
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    records = run / IT
    try:
        while not (records.is_file() and records.read_bytes().count(b"\n") >= 2):
            assert proc.poll() is None, proc.communicate()
            time.sleep(0.005)
    finally:
        proc.kill()
        proc.communicate()
    assert json.loads((run / "run.json").read_text())["status"] == "running"
    assert main(["report", str(run)]) == 3
    captured = capsys.readouterr()
    assert captured.err == UNFINISHED.format(run=run) + "\n"
    assert captured.out.startswith(f"{run}: `wpl-mbd simulate {scenario}") and "status running" in captured.out
    metrics = json.loads((run / "metrics.json").read_text())
    assert metrics["run"]["status"] == "running" and metrics["run"]["unfinished"] is True
    iterations = metrics["methods"]["adam"]["iterations"]
    assert len(iterations) >= 2 and [i["iteration"] for i in iterations] == list(range(1, len(iterations) + 1))
    assert metrics["methods"]["adam"]["error"].startswith("unfinished")
    assert not (run / "timeseries-adam.csv.unflushed").exists()  # its rows are in the CSV now, whole lines
    assert (run / TS).read_bytes().endswith(b"\n")
    assert main(["report", str(run)]) == 3  # and again: the same
    assert capsys.readouterr().err == UNFINISHED.format(run=run) + "\n"
