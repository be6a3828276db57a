"""Study files: expansion into cases (values computed here by hand), swaps, seeds, and errors that
name the file, the key, the value and what is allowed."""

import math

import numpy as np
import pytest
from studies_helpers import REPO, write_study

from wpl_mbd.errors import ConfigError
from wpl_mbd.studies.case_run import apply_swaps, build_case
from wpl_mbd.studies.cases import expand
from wpl_mbd.studies.summary import predicted_converged_at

STUDIES = REPO / "models" / "studies"


def test_grid_values_and_list_make_a_product_in_study_order(tmp_path):
    study = expand(
        write_study(
            tmp_path,
            """
[[vary]]
key = "human.stiffness_N_per_m"
grid = { start = 4.0, stop = 16.0, num = 3, spacing = "log" }

[[vary]]
key = "system.method"
values = ["proposed", "ilc"]
""",
        )
    )
    got = [(c["values"]["human.stiffness_N_per_m"], c["content"]["method"]) for c in study.cases]
    assert got == [
        (4.0, "proposed"),
        (4.0, "ilc"),
        (pytest.approx(8.0), "proposed"),
        (pytest.approx(8.0), "ilc"),
        (16.0, "proposed"),
        (16.0, "ilc"),
    ]
    assert [c["case_id"] for c in study.cases] == [f"{i:06d}" for i in range(6)]
    assert study.cases[2]["content"]["overrides"] == {"human.stiffness_N_per_m": pytest.approx(8.0)}


def test_samples_are_seeded_draws_of_their_distributions(tmp_path):
    study = expand(
        write_study(
            tmp_path,
            """
[sample]
count = 3
seed = 5
[[sample.parameters]]
key = "human.stiffness_N_per_m"
distribution = "uniform"
low = 5.0
high = 15.0
[[sample.parameters]]
key = "scenario.ilc.learning_rate_m_per_N"
distribution = "log-uniform"
low = 0.001
high = 0.1
[[sample.parameters]]
key = "scenario.learning.threshold_N"
distribution = "normal"
mean = 1.0
std = 0.1
""",
        )
    )
    rng = np.random.default_rng(5)  # the documented draw order: one column per parameter
    k = rng.uniform(5.0, 15.0, 3)
    lam = np.exp(rng.uniform(math.log(0.001), math.log(0.1), 3))
    f = rng.normal(1.0, 0.1, 3)
    for i, c in enumerate(study.cases):
        assert c["content"]["overrides"] == {"human.stiffness_N_per_m": k[i]}
        assert c["content"]["scenario_overrides"] == {"ilc.learning_rate_m_per_N": lam[i], "learning.threshold_N": f[i]}


def test_repetitions_get_their_own_seeds_and_jitter(tmp_path):
    study = expand(
        write_study(
            tmp_path,
            """
[[vary]]
keys = ["human.stiffness_N_per_m", "study.variability"]
values = [[10.0, 0.2]]

[repetitions]
count = 3
seed = 9
seed_keys = ["scenario.scenario.seed"]
jitter = { "human.stiffness_N_per_m" = "study.variability" }
""",
        )
    )
    seeds = [c["content"]["scenario_overrides"]["scenario.seed"] for c in study.cases]
    assert len(set(seeds)) == 3
    assert seeds[1] == int(np.random.SeedSequence(9, spawn_key=(1,)).generate_state(1)[0]) % (2**31 - 1)
    for r, c in enumerate(study.cases):
        u = np.random.default_rng(np.random.SeedSequence(9, spawn_key=(r, 1, 0))).uniform(-1.0, 1.0)
        assert c["content"]["overrides"]["human.stiffness_N_per_m"] == pytest.approx(10.0 * (1 + 0.2 * u))
        assert 8.0 <= c["content"]["overrides"]["human.stiffness_N_per_m"] <= 12.0
    assert expand(study.file).fingerprint == study.fingerprint  # the same file gives the same cases
    study.file.write_text(study.file.read_text().replace("seed = 9", "seed = 10"))
    assert expand(study.file).fingerprint != study.fingerprint


def test_a_swap_replaces_the_model_and_drops_connections(tmp_path):
    study = expand(STUDIES / "experiment-robustness-reduced.toml")
    case = next(c for c in study.cases if c["content"]["swaps"] == {"human": "a"})
    from wpl_mbd.config.system_file import load_system_file

    base, _ = load_system_file(study.system_file)
    spec = apply_swaps(base, case["content"]["swap_specs"], "x")
    assert (spec.components["human"].kind, spec.components["human"].model) == ("fmu", "spring_human")
    assert spec.components["human"].parameters == {"stiffness_N_per_m": 200.0, "target_mode": 0}
    pairs = {(c.src, c.dst) for c in spec.connections}
    assert ("robot.vel_{axis}_m_per_s", "human.vel_{axis}_m_per_s") not in pairs
    assert ("controller.iteration", "human.iteration") not in pairs
    assert len(spec.connections) == len(base.connections) - 3
    built = build_case(case["content"], "x")  # the varied stiffness is applied after the swap
    assert built.spec.components["human"].parameters["stiffness_N_per_m"] == case["values"]["human.stiffness_N_per_m"]


def test_removing_a_component_removes_its_connections_and_adds_the_bypass(tmp_path):
    study = expand(
        write_study(
            tmp_path,
            """
[swaps.sensor.fmu]

[swaps.sensor.noise-free]
remove = true
add_connections = [{ from = "human.force_{axis}_N", to = "controller.force_{axis}_N" }]
""",
            system=REPO / "models" / "systems" / "paper-experiment.toml",
        )
    )
    case = study.cases[1]
    assert case["values"] == {"swap.sensor": "noise-free"}
    built = build_case(case["content"], "x")
    assert "sensor" not in built.system.components
    feeds = {c.dst: c.src for c in built.system.connections}
    assert feeds["controller.force_y_N"] == "human.force_y_N"


@pytest.mark.parametrize(
    "body, message",
    [
        (
            '[[vary]]\nkey = "humn.stiffness_N_per_m"\nvalues = [1.0]\n',
            "vary[0] = 'humn.stiffness_N_per_m': no component 'humn' in the system; components: ['controller', 'human', 'robot']",
        ),
        (
            '[[vary]]\nkey = "scenario.ilc.learning_rate_m_per_N"\nvalues = [-0.01]\n',
            "case 000000: scenario.ilc.learning_rate_m_per_N = -0.01: Input should be greater than 0",
        ),
        (
            '[[vary]]\nkey = "scenario.human.target"\nvalues = ["nearest"]\n',
            "scenario.human.target = 'nearest': has no effect: a system file's components take their parameters from the "
            "system file, not from the scenario's [human]; vary 'human.<parameter>' instead",
        ),
        (
            '[[vary]]\nkey = "human.stiffness_N_per_m"\ngrid = { start = 0.0, stop = 2.0, num = 3, spacing = "log" }\n',
            "vary.0.grid: spacing 'log' needs start > 0 and stop > 0, got start = 0.0, stop = 2.0",
        ),
        (
            '[[vary]]\nkey = "human.target_mode"\nvalues = ["same_x", 1]\n',
            "vary[0] = 'human.target_mode': the values of one key must be all numbers, all strings or all booleans; got ['int', 'str']",
        ),
        (
            '[swaps.human.x]\nkind = "fmu"\nmodel = "spring_human"\ndrop_connections = ["robot.vel_x_m_per_s -> human.vel_x_m_per_s"]\n',
            "drop_connections = 'robot.vel_x_m_per_s -> human.vel_x_m_per_s': no such connection in the system file",
        ),
    ],
)
def test_bad_studies_are_rejected_before_any_case_runs(tmp_path, body, message):
    path = write_study(tmp_path, body)
    with pytest.raises(ConfigError) as info:
        expand(path)
    assert str(info.value).startswith(f"{path}: ")
    assert message in str(info.value)


def test_metrics_must_be_fields_of_metrics_json(tmp_path):
    path = write_study(tmp_path, "")
    path.write_text(path.read_text().replace('"waypoints_added"', '"max_force"'))
    with pytest.raises(ConfigError, match=r"study.metrics = .*metric 'max_force' is not a per-iteration field"):
        expand(path)


def test_the_prediction_is_the_contraction_from_the_first_error():
    # e_t = e_1 rho^(t-1): 0.04 * 0.5^(t-1) <= 0.015 first at t = 3 (0.01); rho >= 1 never
    assert predicted_converged_at(0.5, 0.04, 0.015) == 3
    assert predicted_converged_at(1.2, 0.04, 0.015) is None
    assert predicted_converged_at(0.9, 0.01, 0.015) == 1
    assert predicted_converged_at(0.0, 0.04, 0.015) == 2


def test_the_repository_studies_expand():
    sizes = {p.stem: len(expand(p).cases) for p in sorted(STUDIES.glob("*.toml"))}
    assert sizes == {
        "experiment-robustness": 5 * 4 * 3 * 5 * 3,
        "experiment-robustness-reduced": 2 * 2 * 2,
        "paper-sim-readings": 4 * 4 * 2 * 2 * 2 * 3 * 2,
        "three-users": 3 * 5,
    }


def test_simulate_users_is_the_three_users_study_on_another_system():
    from wpl_mbd.studies.users import users_study

    system = REPO / "models" / "systems" / "paper-experiment-spring.toml"
    study = users_study(system, 2, iterations=3)
    assert study.system_file == system.resolve()
    assert len(study.cases) == 2 * 5  # two users, five repetitions each
    assert {
        c["labels"]["label:human.stiffness_N_per_m,scenario.planner.speed_m_per_s,study.variability"]
        for c in study.cases
    } == {"user 1 (200 N/m, 17.5 mm/s, +-10 %)", "user 2 (140 N/m, 14 mm/s, +-25 %)"}
    assert {c["content"]["iterations"] for c in study.cases} == {3}
    with pytest.raises(ConfigError, match=r"--users: the study defines 3 users; K must be in \[1, 3\]"):
        users_study(system, 4)


def test_the_loop_stiffness_is_arm_contact_and_robot_in_series():
    from wpl_mbd.studies.case_run import loop_stiffness

    study = expand(STUDIES / "experiment-robustness-reduced.toml")
    by = {(c["values"]["swap.human"], c["values"]["human.stiffness_N_per_m"]): c["content"] for c in study.cases}
    # msd human (b): arm 200 N/m, contact 2000 N/m (the FMU's start value), compliant robot K_p = 500 N/m
    assert loop_stiffness(by[("b", 200.0)], "x", 200.0) == pytest.approx(1 / (1 / 200 + 1 / 2000 + 1 / 500))
    assert loop_stiffness(by[("b", 800.0)], "x", 800.0) == pytest.approx(1 / (1 / 800 + 1 / 2000 + 1 / 500))
    # the spring of Eq. 4 (a) has no contact spring
    assert loop_stiffness(by[("a", 200.0)], "x", 200.0) == pytest.approx(1 / (1 / 200 + 1 / 500))


def test_a_value_outside_a_declared_range_is_rejected_before_any_case_runs(tmp_path):
    path = write_study(tmp_path, '[[vary]]\nkey = "human.stiffness_N_per_m"\nvalues = [10.0, -5.0]\n')
    with pytest.raises(ConfigError) as info:
        expand(path)
    assert str(info.value) == (
        f"{path}: case 000001: human.stiffness_N_per_m = -5.0: must be a number in [0, inf] N/m "
        "(the declared range of python model 'spring_human')"
    )


def test_the_loop_stiffness_equals_the_analysis_of_the_system_file():
    from wpl_mbd.analysis.from_system_file import system_analysis_params
    from wpl_mbd.studies.case_run import loop_stiffness

    system = REPO / "models" / "systems" / "paper-experiment.toml"
    params, _, _ = system_analysis_params(system)  # the analysis module's chain, from the built system
    content = {"system_file": str(system), "swap_specs": {}, "overrides": {}}
    assert loop_stiffness(content, "x", 200.0) == pytest.approx(params.K_h, rel=1e-12)


def test_a_case_too_long_for_the_step_budget_is_refused_before_any_case_runs(tmp_path, capsys):
    """paper-sim-python at step 0.04 s, 2 iterations: a planner speed of 1e-6 m/s makes one case
    about 1e6 s per metre of path, far past the default budget; ``--max-steps`` lets it through."""
    from wpl_mbd.cli import main
    from wpl_mbd.studies.cases import check_budgets

    path = write_study(tmp_path, '[[vary]]\nkey = "scenario.planner.speed_m_per_s"\nvalues = [0.05, 1e-6]\n')
    out = tmp_path / "out"
    assert main(["sweep", str(path), "--out", str(out), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert f"{path}: case 000001: system.step_s = 0.04: the run is too long" in err and "--max-steps" in err
    assert not (out / "cases").exists()  # nothing ran
    study = expand(path)
    check_budgets(study, limit=10**12)  # within a limit the user raised
    with pytest.raises(ConfigError, match="case 000001"):
        check_budgets(study)
