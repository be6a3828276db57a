"""A case whose FMU rejects a parameter value in fmi2ExitInitializationMode, and a case whose process
crashes, are recorded with their messages; the study completes with every other case."""

import shutil
from pathlib import Path

import pytest
from studies_helpers import fmu_system, write_study

from wpl_mbd.fmu_build import FMUS_DIR, build_model_dir
from wpl_mbd.studies.cases import expand
from wpl_mbd.studies.dataset import read_dataset
from wpl_mbd.studies.sweep import run_study

# path_x_end_m has no declared range, so the builder passes -0.9 and the FMU's own check rejects it
BODY = """
[[vary]]
keys = ["human.stiffness_N_per_m", "human.path_x_end_m"]
values = [[10.0, -0.1], [10.0, -0.9], [20.0, -0.1]]
"""


def _cases(out):
    rows = read_dataset(out).to_pylist()
    return {r["case_id"]: r for r in rows}, rows


def test_an_fmu_error_is_recorded_and_the_study_completes(tmp_path):
    study = expand(write_study(tmp_path, BODY, system=fmu_system(tmp_path)))
    outcome = run_study(study, tmp_path / "out", workers=2, progress=False)
    assert (outcome.ran, outcome.failed) == (3, 1)
    cases, rows = _cases(tmp_path / "out")
    bad = cases["000001"]
    assert bad["human.path_x_end_m"] == -0.9 and bad["status"] == "failed"
    assert "path_x_end_m = -0.9 must be >= path_x_start_m = -0.7" in bad["error"]  # the FMU's own log message
    assert bad["iteration"] is None
    for cid in ("000000", "000002"):
        assert cases[cid]["status"] == "ok" and cases[cid]["error"] is None
        assert sorted(r["iteration"] for r in rows if r["case_id"] == cid) == [1, 2]


def _crashing_spring_fmu(directory: Path) -> Path:
    """Our spring human FMU, changed to abort() the process in fmi2ExitInitializationMode when K > 999 N/m."""
    if shutil.which("cc") is None and shutil.which("gcc") is None:
        pytest.skip("no C compiler")
    src = directory / "spring_human"
    shutil.copytree(FMUS_DIR / "spring_human", src)
    model = src / "spring_human.c"
    text = model.read_text()
    anchor = "fmi2Status model_initialize(Instance *c) {\n"
    assert anchor in text
    model.write_text(
        "#include <stdlib.h>\n"
        + text.replace(anchor, anchor + "    if (c->r[VR_STIFFNESS_N_PER_M] > 999.0) abort();\n")
    )
    return build_model_dir(src, directory / "built")


def test_a_crashing_case_process_is_recorded_and_the_study_completes(tmp_path):
    fmu = _crashing_spring_fmu(tmp_path)
    body = BODY.replace("[10.0, -0.9]", "[5000.0, -0.1]")
    study = expand(write_study(tmp_path, body, system=fmu_system(tmp_path, str(fmu))))
    outcome = run_study(study, tmp_path / "out", workers=1, progress=False)  # one worker: the crash is in the middle
    assert (outcome.ran, outcome.failed) == (3, 1)
    cases, _ = _cases(tmp_path / "out")
    assert cases["000001"]["status"] == "failed"
    assert cases["000001"]["error"] == "the case's process died without a result (signal SIGABRT)"
    assert cases["000000"]["status"] == cases["000002"]["status"] == "ok"


def test_retry_failed_runs_only_the_failed_cases_again(tmp_path):
    study = expand(write_study(tmp_path, BODY, system=fmu_system(tmp_path)))
    run_study(study, tmp_path / "out", workers=2, progress=False)
    again = run_study(study, tmp_path / "out", workers=2, progress=False, retry_failed=True)
    assert (again.skipped, again.ran, again.failed) == (2, 1, 1)
    log = (tmp_path / "out" / "log.txt").read_text().splitlines()
    assert "retry: 1 failed case(s) removed: 000001" in log
    second = log[log.index("retry: 1 failed case(s) removed: 000001") :]
    assert [line for line in second if line.startswith("start ")] == ["start 000001"]
    cases, _ = _cases(tmp_path / "out")
    assert sorted(cases) == ["000000", "000001", "000002"]


def test_a_case_may_start_processes_of_its_own(tmp_path):
    system = fmu_system(tmp_path)
    system.write_text(
        system.read_text().replace(
            'kind = "fmu"\nmodel = "spring_human"', 'kind = "fmu"\nmodel = "spring_human"\nisolate = true'
        )
    )
    study = expand(
        write_study(
            tmp_path, '[[vary]]\nkey = "human.stiffness_N_per_m"\nvalues = [10.0]\n', system=system, iterations=1
        )
    )
    outcome = run_study(study, tmp_path / "out", workers=1, progress=False)  # the FMU runs in a child of the case
    cases, _ = _cases(tmp_path / "out")
    assert (outcome.ran, outcome.failed, cases["000000"]["error"]) == (1, 0, None)
