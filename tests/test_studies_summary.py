"""The summary: the per-value comparison table and its target count, the disagreement table, and
the figures of a small study with repetitions."""

from studies_helpers import write_study

from wpl_mbd.studies.cases import expand
from wpl_mbd.studies.summary import compare_table, markdown, prediction_rows, write_summary
from wpl_mbd.studies.sweep import run_study


def _case(study, i, **columns):
    c = study.cases[i]
    return {
        "case_id": c["case_id"],
        "repetition": 0,
        "status": "ok",
        "error": None,
        "rows": [],
        "iterations_run": 0,
        "converged_at_force_function_zero": None,
        "converged_at_mean_path_error": None,
        **c["values"],
        **columns,
    }


def test_the_compare_table_counts_the_combinations_that_hit_the_target(tmp_path):
    study = expand(
        write_study(
            tmp_path,
            """
[[vary]]
key = "human.target_mode"
values = [0, 1]

[[vary]]
key = "system.method"
values = ["proposed", "adam"]

[summary]
compare = "system.method"
target = { proposed = 3, adam = 5 }
""",
        )
    )
    # same_x (0): proposed 3, adam 5 (the target); nearest (1): proposed 2, adam 4 (the order only)
    its = [3, 5, 2, 4]
    cases = [_case(study, i, converged_at_force_function_zero=n) for i, n in enumerate(its)]
    lines = compare_table(study, cases)
    assert (
        "- `force_function_zero`: 1 of 2 combinations give exactly proposed = 3, adam = 5; 2 give the order proposed < adam (all converged)."
        in lines
    )
    assert (
        "- `mean_path_error`: 0 of 2 combinations give exactly proposed = 3, adam = 5; 0 give the order proposed < adam (all converged)."
        in lines
    )
    assert "| 0 | 3 / - | 5 / - |" in lines and "| 1 | 2 / - | 4 / - |" in lines


def test_a_case_the_analysis_gets_wrong_is_listed(tmp_path):
    study = expand(write_study(tmp_path, '[[vary]]\nkey = "human.stiffness_N_per_m"\nvalues = [10.0, 20.0]\n'))
    rows = [{"iteration": t, "mean_path_error_m": e} for t, e in ((1, 0.04), (2, 0.02), (3, 0.01))]
    common = dict(rows=rows, iterations_run=3, path_error_tolerance_m=0.015, analysis_lambda_m_per_N=0.15)
    # rho = 0.5: predicted 0.04 -> 0.02 -> 0.01, at iteration 3; measured at 3: agrees
    ok = _case(study, 0, analysis_stiffness_N_per_m=10.0, analysis_rho=0.5, converged_at_mean_path_error=3, **common)
    # rho = |1 - 0.15 * 20| = 2: predicted never; measured at 3: disagrees
    bad = _case(study, 1, analysis_stiffness_N_per_m=20.0, analysis_rho=2.0, converged_at_mean_path_error=3, **common)
    preds = prediction_rows(study, [ok, bad])
    assert [p["agrees"] for p in preds] == [True, False]
    assert preds[0]["measured_ratio"] == 0.5  # (0.01 / 0.04)^(1/2)
    text = markdown(study, [ok, bad], [])
    assert "1 of 2 cases agree; 1 disagree." in text
    assert "| 000001 | 20 | 3 | 2 | - | 3 | 0.5 |" in text


def test_a_study_with_repetitions_gets_its_summary_and_figures(tmp_path):
    study = expand(
        write_study(
            tmp_path,
            """
[[vary]]
keys = ["human.stiffness_N_per_m", "scenario.ilc.learning_rate_m_per_N"]
values = [[10.0, 0.015], [20.0, 0.12]]
labels = ["soft", "stiff, fast ILC"]

[repetitions]
count = 2
seed = 3
seed_keys = ["scenario.scenario.seed"]
""",
            iterations=2,
        )
    )
    run_study(study, tmp_path / "out", workers=2, progress=False)
    path = write_summary(study, tmp_path / "out")
    text = path.read_text()
    assert "4 of 4 cases finished, 0 failed." in text
    for name in ("repetitions.png", "analysis-map.png", "vs-lambda_K.png", "vs-human_stiffness_N_per_m.png"):
        assert (tmp_path / "out" / "figures" / name).stat().st_size > 10000
