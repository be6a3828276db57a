"""Interrupting the driver and resuming: the dataset stays readable, no finished case is run again,
none is lost, and every case is in the dataset exactly once.

- SIGINT after 3 cases, then SIGKILL, then to the end (the original scenario).
- A SIGINT or SIGTERM at each phase of a session (set-up, dataset open, pool start, a case
  starting, its result, its write, a finalizer, the shutdown, the summary, the last line):
  the sweep sends it to itself there (``WPL_MBD_SWEEP_SIGNAL_AT``, see studies/interrupts.py).
- A Ctrl-C as a terminal sends it (to the whole process group: driver, forkserver, cases) at a
  spread of moments between the cases, timed from the cases' own measured period.

Every interrupted session must exit 130 with one line on stderr and leave a whole dataset.
Waits are bounded by multiples of the machine's measured pace (conftest.measure_pace), not by
fixed wall-clock figures.
"""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from studies_helpers import REPO, write_study

from wpl_mbd.studies.dataset import read_dataset
from wpl_mbd.studies.interrupts import EXIT_INTERRUPTED, HOOK_ENV

N_CASES = 16
BODY = f"""
[[vary]]
key = "human.stiffness_N_per_m"
grid = {{ start = 5.0, stop = 30.0, num = {N_CASES}, spacing = "linear" }}
"""
#: A driver session's bound, in paces: start-up, set-up and the forkserver's preload are a few paces.
SESSION_PACES = 60.0
#: Per case (each is a fraction of a pace here), on top of a session's bound.
CASE_PACES = 10.0


def _driver(study: Path, out: Path, *extra: str, hook: str | None = None, group: bool = False) -> subprocess.Popen:
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    env.pop(HOOK_ENV, None)
    if hook is not None:
        env[HOOK_ENV] = hook
    return subprocess.Popen(
        [sys.executable, "-m", "wpl_mbd.cli", "sweep", str(study), "--out", str(out), "--no-progress", *extra],
        env=env,
        cwd=REPO,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=group,  # its own process group: a terminal's Ctrl-C reaches the group
    )


def _finished(out: Path) -> set[str]:
    return (
        {p.stem.removeprefix("case-") for p in (out / "cases").glob("case-*.parquet")}
        if (out / "cases").is_dir()
        else set()
    )


def _wait_for(out: Path, n: int, proc: subprocess.Popen, bound_s: float) -> None:
    end = time.monotonic() + bound_s
    while len(_finished(out)) < n:
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < end, f"the driver made no progress within {bound_s:.0f} s (a measured bound)"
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


def _done_per_session(out: Path) -> list[set[str]]:
    """The ids each driver session recorded, from log.txt."""
    sessions: list[set[str]] = []
    for line in (out / "log.txt").read_text().splitlines():
        if line.startswith("session:"):
            sessions.append(set())
        elif line.startswith("done "):
            sessions[-1].add(line.split()[1])
    return sessions


def _check_every_case_once(out: Path, n_cases: int) -> None:
    expected = {f"{i:06d}" for i in range(n_cases)}
    rows = read_dataset(out).to_pylist()
    ids = [r["case_id"] for r in rows]
    assert set(ids) == expected
    assert all(ids.count(i) == 2 for i in expected)  # each case once, with its 2 iterations
    assert all(r["status"] == "ok" for r in rows)  # no case recorded as crashed by an interrupt
    assert not list((out / "cases").glob(".*"))  # no half-written file left
    finished: set[str] = set()
    for started, done in zip(_sessions(out), _done_per_session(out)):
        assert not set(started) & finished  # a case finished in one session is never started again
        finished |= done
    assert finished == expected


def test_interrupt_kill_and_resume(tmp_path, pace):
    study, out = write_study(tmp_path, BODY), tmp_path / "out"
    expected = {f"{i:06d}" for i in range(N_CASES)}
    bound = SESSION_PACES * pace

    proc = _driver(study, out, "--workers", "1")  # 1: SIGINT after 3 cases
    _wait_for(out, 3, proc, bound + 3 * CASE_PACES * pace)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=bound)
    assert proc.returncode == 130, err
    assert "interrupted (SIGINT)" in err and "resume" in err
    after_int = _finished(out)
    assert 3 <= len(after_int) < N_CASES
    assert sorted(read_dataset(out).column("case_id").unique().to_pylist()) == sorted(after_int)

    proc = _driver(study, out, "--workers", "1")  # 2: SIGKILL after 3 more
    _wait_for(out, len(after_int) + 3, proc, bound + 3 * CASE_PACES * pace)
    proc.kill()
    proc.wait(timeout=bound)
    after_kill = _finished(out)
    assert len(after_kill) < N_CASES and after_int < after_kill
    table = read_dataset(out)  # readable after the kill
    assert sorted(set(table.column("case_id").to_pylist())) == sorted(after_kill)

    proc = _driver(study, out, "--workers", "1")  # 3: to the end
    stdout, err = proc.communicate(timeout=bound + N_CASES * CASE_PACES * pace)
    assert proc.returncode == 0, err
    assert f"{N_CASES} cases, {len(after_kill)} already done, {N_CASES - len(after_kill)} run now" in stdout

    sessions = _sessions(out)
    assert len(sessions) == 3
    assert not set(sessions[1]) & after_int  # no finished case started again
    assert not set(sessions[2]) & after_kill
    assert set(sessions[2]) == expected - after_kill  # none lost
    _check_every_case_once(out, N_CASES)


def _assert_interrupted(
    proc: subprocess.Popen, out: Path, signal_name: str, bound_s: float, n_cases: int, phase: str = "a moment"
) -> None:
    """Exit 130, one line on stderr naming the signal and what the dataset holds; the dataset whole."""
    stdout, err = proc.communicate(timeout=bound_s)
    lines = [line for line in err.splitlines() if not line.startswith("wpl-mbd test hook:")]
    assert proc.returncode == EXIT_INTERRUPTED, (phase, stdout, err)
    assert len(lines) == 1, err  # no traceback, no "Exception ignored in: <Finalize object ...>"
    assert lines[0].startswith(f"interrupted ({signal_name}): "), err
    assert stdout == ""  # no "finished" line: it was interrupted
    done = _finished(out)
    if "before any case ran" not in lines[0]:
        # a resume, or (the cases all done, interrupted in the summary) the command that writes the summary
        assert lines[0].endswith(("run the same command to resume", "--summarize` writes it")), lines[0]
        assert f": {len(done)} of {n_cases} cases are in " in lines[0]
    if done:
        table = read_dataset(out)  # readable, each file whole
        assert set(table.column("case_id").to_pylist()) == done
        assert set(table.column("status").to_pylist()) == {"ok"}
    assert not list((out / "cases").glob(".*")) if (out / "cases").is_dir() else True


#: (where the sweep signals itself, the signal): every phase of a session, in order, and its finalizers
PHASES = [
    ("setup", "SIGINT"),
    ("expanded", "SIGTERM"),
    ("opened", "SIGINT"),
    ("executor+150", "SIGINT"),  # while the forkserver starts and preloads
    ("case-started@2+20", "SIGTERM"),  # while a case runs
    ("case-result~finalizer", "SIGINT"),  # inside a Finalize callback, as gc runs them: was exit 0
    ("write-tmp", "SIGTERM"),  # the case's file written, not yet renamed into place
    ("written@2~finalizer", "SIGINT"),
    ("shutdown", "SIGINT"),
    ("finished", "SIGTERM"),
    ("summary", "SIGINT"),
    ("final", "SIGINT"),  # the summary written, the last line not yet printed
]


def test_a_signal_at_every_phase_exits_130_and_the_study_resumes(tmp_path, pace):
    n_cases = 2 * len(PHASES) + 4  # each session runs at most 2 (--limit 2): the last one has work left
    body = BODY.replace(f"num = {N_CASES}", f"num = {n_cases}")
    study, out = write_study(tmp_path, body), tmp_path / "out"
    bound = SESSION_PACES * pace + 2 * CASE_PACES * pace
    for phase, name in PHASES:
        proc = _driver(study, out, "--workers", "2", "--limit", "2", hook=f"{phase}/{name}")
        _assert_interrupted(proc, out, name, bound, n_cases, phase)
    assert 0 < len(_finished(out)) < n_cases
    proc = _driver(study, out, "--workers", "2")  # the rest, to the end
    stdout, err = proc.communicate(timeout=bound + n_cases * CASE_PACES * pace)
    assert proc.returncode == 0, err
    assert f"{n_cases} cases, " in stdout
    _check_every_case_once(out, n_cases)


def test_a_ctrl_c_between_any_two_moments_exits_130(tmp_path, pace):
    """As a terminal's Ctrl-C: SIGINT to the driver's process group (the forkserver and the case
    processes get it too; they ignore it, the driver decides), at a spread of moments."""
    fractions = (0.0, 0.2, 0.4, 0.6, 0.8, 1.2)
    n_cases = 4 * len(fractions) + 6  # each session runs 2 cases, then a part of a third or fourth
    body = BODY.replace(f"num = {N_CASES}", f"num = {n_cases}")
    study, out = write_study(tmp_path, body), tmp_path / "out"
    bound = SESSION_PACES * pace + 4 * CASE_PACES * pace
    # moments after a case was recorded, in fractions of the cases' period as measured in this
    # session (finish to finish): every phase of the next case falls somewhere in [0, 1.2)
    for fraction in fractions:
        before = len(_finished(out))
        proc = _driver(study, out, "--workers", "1", group=True)
        _wait_for(out, before + 1, proc, bound)
        t1 = time.monotonic()
        _wait_for(out, before + 2, proc, bound)
        time.sleep(fraction * (time.monotonic() - t1))
        assert proc.poll() is None, "the driver ended before the moment"
        os.killpg(proc.pid, signal.SIGINT)
        _assert_interrupted(proc, out, "SIGINT", bound, n_cases)
    assert len(_finished(out)) < n_cases
    proc = _driver(study, out, "--workers", "2")
    _, err = proc.communicate(timeout=bound + n_cases * CASE_PACES * pace)
    assert proc.returncode == 0, err
    _check_every_case_once(out, n_cases)
