"""The same study on the process pool and on a LocalCluster of two workers gives the same dataset,
and each case equals the same system built and run directly with the case's values."""

import math

import pytest
from studies_helpers import PAPER_SIM, PYTHON_SYSTEM, write_study

from wpl_mbd.assembly import load_system
from wpl_mbd.report.metrics import method_metrics
from wpl_mbd.studies.cases import expand
from wpl_mbd.studies.dataset import read_dataset
from wpl_mbd.studies.sweep import run_study

BODY = """
[[vary]]
key = "human.stiffness_N_per_m"
values = [10.0, 25.0]

[sample]
count = 2
seed = 11
[[sample.parameters]]
key = "scenario.ilc.learning_rate_m_per_N"
distribution = "log-uniform"
low = 0.01
high = 0.1
"""


def _run_direct(tmp_path, stiffness: float, learning_rate: float) -> dict:
    """The system run through files and load_system, without the study code."""
    text = PAPER_SIM.read_text()
    line = "learning_rate_m_per_N = 0.015 # lambda (Table I)"
    assert text.count(line) == 1
    scenario = tmp_path / "paper-sim-lambda.toml"
    scenario.write_text(text.replace(line, f"learning_rate_m_per_N = {learning_rate!r}"))
    system = tmp_path / "system.toml"
    system.write_text(PYTHON_SYSTEM.read_text().replace('scenario = "../paper-sim.toml"', f'scenario = "{scenario}"'))
    built = load_system(system, iterations=2, overrides={"human.stiffness_N_per_m": stiffness})
    assert built.scenario.ilc.learning_rate_m_per_N == learning_rate
    return method_metrics(built.scenario, built.run())


def _rows(out):
    t = read_dataset(out).drop_columns(["wall_s"])
    return sorted(t.to_pylist(), key=lambda r: (r["case_id"], r["iteration"]))


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    return expand(write_study(tmp_path_factory.mktemp("study"), BODY))


def test_process_pool_and_local_cluster_give_identical_datasets(study, tmp_path):
    pytest.importorskip("distributed")
    pool = run_study(study, tmp_path / "pool", workers=2, progress=False)
    dask = run_study(study, tmp_path / "dask", workers=2, scheduler="local", progress=False)
    assert (pool.ran, pool.failed, dask.ran, dask.failed) == (4, 0, 4, 0)
    a, b = _rows(tmp_path / "pool"), _rows(tmp_path / "dask")
    assert len(a) == 4 * 2  # 4 cases x 2 iterations
    assert a == b


def test_a_case_equals_the_system_run_directly(study, tmp_path):
    run_study(study, tmp_path / "pool", workers=2, progress=False)
    rows = _rows(tmp_path / "pool")
    case = study.cases[3]
    # an independent build of the same system with the sampled lambda, by the public builder
    import numpy as np

    lam = float(np.exp(np.random.default_rng(11).uniform(math.log(0.01), math.log(0.1), 2))[1])
    assert case["values"]["scenario.ilc.learning_rate_m_per_N"] == lam
    direct = _run_direct(tmp_path, stiffness=25.0, learning_rate=lam)
    from wpl_mbd.studies.spec import METRIC_FIELDS

    assert set(METRIC_FIELDS) == set(direct["iterations"][0]) - {"iteration"}  # a study may keep any of them
    mine = [r for r in rows if r["case_id"] == case["case_id"]]
    assert [r["mean_path_error_m"] for r in mine] == [r["mean_path_error_m"] for r in direct["iterations"]]
    assert [r["max_force_N"] for r in mine] == [r["max_force_N"] for r in direct["iterations"]]
    assert mine[0]["analysis_rho"] == pytest.approx(abs(1 - lam * 25.0), rel=1e-12)


def test_time_series_are_kept_when_asked(tmp_path):
    import pyarrow.parquet as pq

    path = write_study(tmp_path, '[[vary]]\nkey = "human.stiffness_N_per_m"\nvalues = [10.0]\n', iterations=1)
    path.write_text(path.read_text().replace("[study]\n", "[study]\ntimeseries = true\n"))
    study = expand(path)
    run_study(study, tmp_path / "out", workers=1, progress=False)
    table = pq.read_table(tmp_path / "out" / "timeseries" / "case-000000.parquet")
    run = load_system(PYTHON_SYSTEM, iterations=1).run()  # the same system, run here
    assert table.column_names == run.recorder.columns
    assert table.column("robot.pos_y_m").to_pylist() == run.recorder["robot.pos_y_m"].tolist()
