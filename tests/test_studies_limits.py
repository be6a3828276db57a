"""A study's limits (issue 20, item 4, and the study cases of item 5), each through the real CLI with its
exact line and exit status: a study name that leaves results/, a study too large to expand, damaged
case files, an unreachable Dask scheduler, a SIGTERM during the summary, ``--out`` a file or a read-only
folder; and the did-you-mean of an unknown component parameter."""

from __future__ import annotations

import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
from studies_helpers import PYTHON_SYSTEM, REPO, write_study

from wpl_mbd.assembly.registry import describe
from wpl_mbd.studies.interrupts import HOOK_ENV

GRID = """
[[vary]]
key = "human.stiffness_N_per_m"
grid = { start = 5.0, stop = 30.0, num = 4, spacing = "linear" }
"""


def cli(*args: str, cwd: Path | None = None, env: dict | None = None, prefix: tuple = ()):
    """``wpl-mbd ARGS --no-progress`` in a process of its own."""
    environment = {k: v for k, v in os.environ.items() if k != HOOK_ENV}
    environment.update({"PYTHONPATH": str(REPO), **(env or {})})
    return subprocess.run(
        [*prefix, sys.executable, "-m", "wpl_mbd.cli", *args, "--no-progress"],
        env=environment,
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=600,
    )


# ------------------------------------------------------------------ a study's name names its folder


def test_a_study_name_with_a_path_is_refused_and_nothing_is_written(tmp_path):
    study = write_study(tmp_path, GRID, name="t")
    study.write_text(study.read_text().replace('name = "t"', 'name = "../../evil"'))
    work = tmp_path / "a" / "b"
    work.mkdir(parents=True)
    proc = cli("sweep", str(study), "--limit", "1", cwd=work)
    assert (proc.returncode, proc.stdout) == (2, "")
    assert proc.stderr == (
        f"error: {study}: study.name = '../../evil': must be a plain name (letters, digits, spaces, '-', '_', "
        "'.', '+'; no path separator, no '..', not starting with '.' or '-'): it names the output folder "
        "results/<name>\n"
    )
    assert sorted(p.name for p in tmp_path.rglob("*")) == ["a", "b", "t.toml"]


# ------------------------------------------------------------------ a study's size, before its expansion


def test_a_study_of_two_hundred_million_cases_is_refused_from_its_figures(tmp_path):
    body = """
[[vary]]
key = "human.stiffness_N_per_m"
grid = { start = 5.0, stop = 30.0, num = 10000, spacing = "linear" }

[[vary]]
key = "scenario.ilc.learning_rate_m_per_N"
grid = { start = 0.001, stop = 0.01, num = 10000, spacing = "linear" }

[repetitions]
count = 2
seed = 1
"""
    study = write_study(tmp_path, body)
    line = (
        f"error: {study}: 200,000,000 cases = 10,000 (vary[0]) x 10,000 (vary[1]) x 2 (repetitions.count): "
        "more than {limit} ({which}); expanding them would take about 500.0 GB of memory and 3 h before the "
        "first case runs: give --max-cases 200000000 to run them all, or fewer values\n"
    )
    for command in (("sweep", str(study), "--out", str(tmp_path / "out")), ("check", str(study))):
        proc = cli(*command)
        assert (proc.returncode, proc.stdout) == (2, "")
        assert proc.stderr == line.format(limit="100,000", which="the default limit")
    proc = cli("sweep", str(study), "--out", str(tmp_path / "out"), "--max-cases", "1000000")
    assert (proc.returncode, proc.stderr) == (2, line.format(limit="1,000,000", which="the limit of --max-cases"))
    assert not (tmp_path / "out").exists()


def test_check_prints_a_study_s_count_and_max_cases_sets_the_bound(tmp_path):
    body = GRID.replace("num = 4", "num = 3") + "\n[repetitions]\ncount = 2\nseed = 1\n"
    study = write_study(tmp_path, body)
    proc = cli("check", str(study))
    assert (proc.returncode, proc.stderr) == (0, "")
    assert proc.stdout == (
        f"{study}: valid study file 't': 6 cases = 3 (vary[0]) x 2 (repetitions.count); 1 structure(s) built "
        "without running, every case within the step budget; `wpl-mbd sweep` writes results/studies/t/\n"
    )
    proc = cli("check", str(study), "--max-cases", "5")
    assert (proc.returncode, proc.stdout) == (2, "")
    assert proc.stderr == (
        f"error: {study}: 6 cases = 3 (vary[0]) x 2 (repetitions.count): more than 5 (the limit of --max-cases); "
        "expanding them would take about 15.0 kB of memory and less than a second before the first case runs: "
        "give --max-cases 6 to run them all, or fewer values\n"
    )
    assert cli("check", str(study), "--max-cases", "6").returncode == 0
    proc = cli("check", str(study), "--max-cases", "0")
    assert proc.returncode == 2 and proc.stderr.endswith("wpl-mbd: error: --max-cases = 0: must be >= 1\n")


# ------------------------------------------------------------------ damaged case files


def _damage(out: Path) -> None:
    cases = out / "cases"
    (cases / "case-000003.parquet").write_bytes((cases / "case-000003.parquet").read_bytes()[:300])  # cut
    (cases / "case-000001.parquet").write_bytes(b"")  # emptied


def _warnings(out: Path, then: str, *ids: str) -> str:
    """The lines the damage of ``ids`` gives, with the names the files were moved to."""
    moved = {p.name.split(".")[0]: p for p in (out / "damaged").iterdir()}
    assert sorted(moved) == sorted(f"case-{i}" for i in ids)
    reasons = {
        "000001": "ArrowInvalid: Parquet file size is 0 bytes",
        "000003": "ArrowInvalid: Parquet magic bytes not found in footer. Either the file is corrupted or this "
        "is not a parquet file.",
    }
    return "".join(
        f"warning: {out}/cases/case-{i}.parquet is damaged ({reasons[i]}); moved to {moved[f'case-{i}']}; {then}\n"
        for i in ids
    )


def test_damaged_case_files_are_moved_aside_and_run_again(tmp_path):
    study, out = write_study(tmp_path, GRID), tmp_path / "out"
    assert cli("sweep", str(study), "--out", str(out), "--workers", "2").returncode == 0
    _damage(out)
    proc = cli("sweep", str(study), "--out", str(out), "--workers", "2")
    assert proc.returncode == 0
    assert proc.stderr == _warnings(out, "its case runs again", "000001", "000003")
    assert proc.stdout == (
        f"t: 4 cases, 2 already done, 2 run now, 0 of them failed; dataset {out}/cases, summary {out}/summary.md\n"
    )
    listed = json.loads((out / "run.json").read_text())["files"]
    assert {f"damaged/{p.name}" for p in (out / "damaged").iterdir()} <= set(listed)
    assert "4 of 4 cases finished, 0 failed." in (out / "summary.md").read_text()
    assert sorted(p.name for p in (out / "cases").iterdir()) == [f"case-00000{i}.parquet" for i in range(4)]

    # --summarize: left out of the summary, with the same line; the next sweep runs it again
    shutil.rmtree(out / "damaged")
    _damage(out)
    proc = cli("sweep", str(study), "--out", str(out), "--summarize")
    assert proc.returncode == 0 and proc.stdout == f"summary written to {out}/summary.md\n"
    then = "left out of the summary; the next sweep of this study runs it again"
    assert proc.stderr == _warnings(out, then, "000001", "000003")
    assert "2 of 4 cases finished, 0 failed." in (out / "summary.md").read_text()

    # --retry-failed (which reads every case's status) on a damaged folder
    shutil.rmtree(out / "damaged")
    (out / "cases" / "case-000000.parquet").write_bytes(b"")
    proc = cli("sweep", str(study), "--out", str(out), "--retry-failed", "--workers", "2")
    assert proc.returncode == 0
    assert proc.stderr == (
        f"warning: {out}/cases/case-000000.parquet is damaged (ArrowInvalid: Parquet file size is 0 bytes); "
        f"moved to {next((out / 'damaged').iterdir())}; its case runs again\n"
    )
    assert proc.stdout.startswith("t: 4 cases, 1 already done, 3 run now, 0 of them failed;")


# ------------------------------------------------------------------ the Dask scheduler


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_a_scheduler_that_refuses_or_does_not_answer_is_one_line_and_nothing_is_written(tmp_path):
    study, out = write_study(tmp_path, GRID), tmp_path / "out"
    address = f"tcp://127.0.0.1:{_free_port()}"  # nothing listens there
    proc = cli("sweep", str(study), "--out", str(out), "--scheduler", address)
    assert (proc.returncode, proc.stdout) == (2, "")
    assert proc.stderr == f"error: cannot reach the Dask scheduler at {address}: connection refused\n"
    with socket.socket() as silent:  # a port that takes the connection and never speaks Dask
        silent.bind(("127.0.0.1", 0))
        silent.listen(8)
        address = f"tcp://127.0.0.1:{silent.getsockname()[1]}"
        env = {"DASK_DISTRIBUTED__COMM__TIMEOUTS__CONNECT": "1s"}  # the user's own limit
        proc = cli("sweep", str(study), "--out", str(out), "--scheduler", address, env=env)
    assert (proc.returncode, proc.stdout) == (2, "")
    assert proc.stderr == (
        f"error: cannot reach the Dask scheduler at {address}: a connection opens but no Dask scheduler answers "
        "within 1 s (another service's port?); Dask's distributed.comm.timeouts.connect sets how long to wait\n"
    )
    assert not out.exists()


# ------------------------------------------------------------------ a SIGTERM during the summary


def test_a_sigterm_during_the_summary_exits_130_and_says_how_to_write_it(tmp_path):
    study, out = write_study(tmp_path, GRID), tmp_path / "out"
    proc = cli("sweep", str(study), "--out", str(out), "--workers", "2", env={HOOK_ENV: "summary/SIGTERM"})
    assert (proc.returncode, proc.stdout) == (130, "")
    command = f"wpl-mbd sweep {study} --out {out} --workers 2 --no-progress --summarize"
    assert proc.stderr == (
        "wpl-mbd test hook: SIGTERM at summary@1\n"
        f"interrupted (SIGTERM): 4 of 4 cases are in {out}/cases, but {out}/summary.md was not written (or is "
        f"not up to date): `{command}` writes it\n"
    )
    assert not (out / "summary.md").exists()
    assert json.loads((out / "run.json").read_text())["status"] == "interrupted"
    proc = cli(*command.split()[1:-2], "--summarize")  # what the line says
    assert (proc.returncode, proc.stdout) == (0, f"summary written to {out}/summary.md\n")
    assert "4 of 4 cases finished, 0 failed." in (out / "summary.md").read_text()

    # a SIGTERM from outside while the summary is being drawn (its figures/ folder is made first)
    shutil.rmtree(out / "figures")
    (out / "summary.md").unlink()
    env = {k: v for k, v in os.environ.items() if k != HOOK_ENV}
    argv = [sys.executable, "-m", "wpl_mbd.cli", "sweep", str(study), "--out", str(out), "--no-progress"]
    driver = subprocess.Popen(
        argv, env={**env, "PYTHONPATH": str(REPO)}, stdout=subprocess.PIPE, stderr=subprocess.PIPE
    )
    while not (out / "figures").is_dir() and driver.poll() is None:
        time.sleep(0.002)
    driver.send_signal(signal.SIGTERM)
    stdout, stderr = driver.communicate(timeout=600)
    assert (driver.returncode, stdout.decode()) == (130, "")
    command = f"wpl-mbd sweep {study} --out {out} --no-progress --summarize"
    assert stderr.decode() == (
        f"interrupted (SIGTERM): 4 of 4 cases are in {out}/cases, but {out}/summary.md was not written (or is "
        f"not up to date): `{command}` writes it\n"
    )
    assert not (out / "summary.md").exists() and not [p for p in (out / "figures").iterdir() if p.suffix == ".png"]

    # once the summary is written, the line is the usual one (nothing is missing)
    proc = cli("sweep", str(study), "--out", str(out), env={HOOK_ENV: "summary-written/SIGTERM"})
    assert proc.returncode == 130
    assert proc.stderr.splitlines()[-1] == (
        f"interrupted (SIGTERM): 4 of 4 cases are in {out}/cases; run the same command to resume"
    )


# ------------------------------------------------------------------ --out a file or a read-only folder


def _read_only(folder: Path) -> tuple[tuple, str]:
    """Make ``folder`` one the CLI cannot write: (the command prefix that does it, the OS's reason). Not
    root: mode 0555; root: a read-only bind mount in a mount namespace of the command's own."""
    if os.geteuid() != 0:
        folder.chmod(0o555)
        return (), "Permission denied"
    script = 'mount --bind "$1" "$1" && mount -o remount,ro,bind "$1" "$1" && shift && exec "$@"'
    prefix = ("unshare", "-m", "sh", "-c", script, "sh", str(folder))
    if shutil.which("unshare"):
        probe = subprocess.run([*prefix, "sh", "-c", f'! touch "{folder}/probe"'], capture_output=True)
        if probe.returncode == 0 and not (folder / "probe").exists():
            return prefix, "Read-only file system"
    pytest.skip("root, and no read-only bind mount here")


def test_sweep_out_a_file_or_a_read_only_folder_is_one_line(tmp_path):
    study = write_study(tmp_path, GRID)
    file = tmp_path / "notes.txt"
    file.write_text("mine\n")
    proc = cli("sweep", str(study), "--out", str(file))
    assert (proc.returncode, proc.stdout) == (2, "")
    assert proc.stderr == f"error: output folder {file} is a file, not a folder: choose a folder (--out DIR)\n"
    assert file.read_text() == "mine\n"
    proc = cli("sweep", str(study), "--out", str(file / "sub"))
    assert proc.stderr == f"error: cannot create output folder {file}/sub: Not a directory\n"
    proc = cli("sweep", str(study), "--out", str(file), "--summarize")
    assert (proc.returncode, proc.stderr) == (
        2,
        f"error: output folder {file} is a file, not a folder: give the folder of the study's results\n",
    )

    ro = tmp_path / "ro"
    ro.mkdir()
    try:
        prefix, reason = _read_only(ro)
        proc = cli("sweep", str(study), "--out", str(ro), prefix=prefix)
        assert (proc.returncode, proc.stdout) == (2, "")
        assert proc.stderr == f"error: output folder {ro} is not writable: cannot create .wpl-mbd.lock: {reason}\n"
        proc = cli("sweep", str(study), "--out", str(ro / "sub"), prefix=prefix)
        assert (proc.returncode, proc.stderr) == (2, f"error: cannot create output folder {ro}/sub: {reason}\n")
    finally:
        ro.chmod(0o755)
    assert list(ro.iterdir()) == []


# ------------------------------------------------------------------ an unknown parameter: did you mean


def test_an_unknown_parameter_suggests_the_closest_one(tmp_path):
    system = tmp_path / "sys.toml"
    text = PYTHON_SYSTEM.read_text().replace('"../paper-sim.toml"', f'"{REPO / "models" / "paper-sim.toml"}"')
    assert "stiffness_N_per_m = 10.0" in text
    system.write_text(text.replace("stiffness_N_per_m = 10.0", "stifness_N_per_m = 10.0"))
    names = [p.name for p in describe("python", "spring_human").parameters]
    proc = cli("check", str(system))
    assert (proc.returncode, proc.stdout) == (2, "")
    assert proc.stderr == (
        f"error: {system}: components.human.parameters.stifness_N_per_m = 10.0: not a parameter of python model "
        f"'spring_human'; parameters: {names}; did you mean stiffness_N_per_m?\n"
    )
    study = write_study(tmp_path, GRID.replace("human.stiffness_N_per_m", "human.stifness_N_per_m"))
    proc = cli("check", str(study))
    assert (proc.returncode, proc.stdout) == (2, "")
    assert proc.stderr == (
        f"error: {study}: case 000000 (the base system): {PYTHON_SYSTEM}: components.human.parameters."
        f"stifness_N_per_m = 5.0: not a parameter of python model 'spring_human'; parameters: {names}; did you "
        "mean stiffness_N_per_m?\n"
    )
