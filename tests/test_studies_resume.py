"""Interrupting the driver (SIGINT, then SIGKILL) and resuming: the dataset stays readable, no
finished case is run again, none is lost, and every case is in the dataset exactly once."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from studies_helpers import REPO, write_study

from wpl_mbd.studies.dataset import read_dataset

N_CASES = 16
BODY = f"""
[[vary]]
key = "human.stiffness_N_per_m"
grid = {{ start = 5.0, stop = 30.0, num = {N_CASES}, spacing = "linear" }}
"""


def _driver(study: Path, out: Path) -> subprocess.Popen:
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    return subprocess.Popen(
        [
            sys.executable,
            "-m",
            "wpl_mbd.cli",
            "sweep",
            str(study),
            "--out",
            str(out),
            "--workers",
            "1",
            "--no-progress",
        ],
        env=env,
        cwd=REPO,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def _finished(out: Path) -> set[str]:
    return (
        {p.stem.removeprefix("case-") for p in (out / "cases").glob("case-*.parquet")}
        if (out / "cases").is_dir()
        else set()
    )


def _wait_for(out: Path, n: int, proc: subprocess.Popen, timeout_s: float = 120.0) -> None:
    end = time.monotonic() + timeout_s
    while len(_finished(out)) < n:
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < end, "the driver made no progress"
        time.sleep(0.05)


def _sessions(out: Path) -> list[list[str]]:
    """The ids each driver session started, from log.txt."""
    sessions: list[list[str]] = []
    for line in (out / "log.txt").read_text().splitlines():
        if line.startswith("session:"):
            sessions.append([])
        elif line.startswith("start "):
            sessions[-1].append(line.split()[1])
    return sessions


def test_interrupt_kill_and_resume(tmp_path):
    study, out = write_study(tmp_path, BODY), tmp_path / "out"
    expected = {f"{i:06d}" for i in range(N_CASES)}

    proc = _driver(study, out)  # 1: SIGINT after 3 cases
    _wait_for(out, 3, proc)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "interrupted" in err and "resume" in err
    after_int = _finished(out)
    assert 3 <= len(after_int) < N_CASES
    assert sorted(read_dataset(out).column("case_id").unique().to_pylist()) == sorted(after_int)

    proc = _driver(study, out)  # 2: SIGKILL after 3 more
    _wait_for(out, len(after_int) + 3, proc)
    proc.kill()
    proc.wait(timeout=30)
    after_kill = _finished(out)
    assert len(after_kill) < N_CASES and after_int < after_kill
    table = read_dataset(out)  # readable after the kill
    assert sorted(set(table.column("case_id").to_pylist())) == sorted(after_kill)

    proc = _driver(study, out)  # 3: to the end
    stdout, err = proc.communicate(timeout=300)
    assert proc.returncode == 0, err
    assert f"{N_CASES} cases, {len(after_kill)} already done, {N_CASES - len(after_kill)} run now" in stdout

    sessions = _sessions(out)
    assert len(sessions) == 3
    assert not set(sessions[1]) & after_int  # no finished case started again
    assert not set(sessions[2]) & after_kill
    assert set(sessions[2]) == expected - after_kill  # none lost
    rows = read_dataset(out).to_pylist()
    ids = [r["case_id"] for r in rows]
    assert set(ids) == expected
    assert all(ids.count(i) == 2 for i in expected)  # each case once, with its 2 iterations
    assert not list((out / "cases").glob(".*"))  # no half-written file left
