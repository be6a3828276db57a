"""ILC law (Eq. 12) and its contraction (Eq. 15) on the linear spring model, end to end."""

import numpy as np
import pytest
from conftest import with_changes

from wpl_mbd.assembly import run_method
from wpl_mbd.errors import LearningError
from wpl_mbd.evaluation.metrics import iteration_metrics
from wpl_mbd.learning.ilc import ilc_update


def test_ilc_update_is_eq12():
    w = np.array([[0.0, 1.0, 0.0], [1.0, 2.0, 0.0]])
    f = np.array([[0.0, 2.0, 0.0], [0.0, -4.0, 0.0]])
    assert np.allclose(ilc_update(w, f, 0.5), [[0.0, 2.0, 0.0], [1.0, 0.0, 0.0]])


def test_ilc_update_needs_one_force_per_waypoint():
    with pytest.raises(LearningError, match="one force per waypoint"):
        ilc_update(np.zeros((3, 3)), np.zeros((2, 3)), 0.1)


def _errors(summary, path):
    w = summary.waypoints
    return w[:, 1] - path.y(w[:, 0])


def test_spatial_ilc_error_contracts_by_exactly_one_minus_lambda_kh(paper_sim):
    scenario = with_changes(paper_sim, scenario__iterations=6)
    run = run_method(scenario, "ilc")
    assert run.error is None and len(run.records) == 6
    path, lam, k = (
        scenario.path.geometry(),
        scenario.spatial_ilc.learning_rate_m_per_N,
        scenario.human.stiffness_N_per_m,
    )
    errors = [_errors(r.summary, path) for r in run.records]
    assert np.max(np.abs(errors[0])) == pytest.approx(0.2)  # W_0 is the straight line: error = the sinusoid
    for e_t, e_next in zip(errors, errors[1:]):
        assert np.allclose(e_next, (1 - lam * k) * e_t, rtol=0, atol=1e-12)
    # the maximum force of iteration t is K_h * 0.2 m * (1 - lambda K_h)^(t-1)  (peaks lie on grid points)
    rows = iteration_metrics(run, path)
    for row in rows:
        assert row["max_force_N"] == pytest.approx(10 * 0.2 * 0.85 ** (row["iteration"] - 1), rel=1e-6)


def test_proposed_ilc_step_contracts_the_adam_waypoints(paper_sim):
    # Eq. 13-15: F_t = K_h (W_tar - W_t*)  =>  E_{t+1} = (1 - lambda K_h) E_t*
    scenario = with_changes(paper_sim, scenario__iterations=3)
    run = run_method(scenario, "proposed")
    path, lam, k = scenario.path.geometry(), scenario.ilc.learning_rate_m_per_N, scenario.human.stiffness_N_per_m
    for r in run.records:
        s = r.summary
        e_star = s.waypoints_star[:, 1] - path.y(s.waypoints_star[:, 0])
        e_next = s.next_waypoints[:, 1] - path.y(s.next_waypoints[:, 0])
        assert np.allclose(s.forces[:, 1], -k * e_star, atol=1e-12)
        assert np.allclose(e_next, (1 - lam * k) * e_star, atol=1e-12)


def test_adam_only_carries_the_optimised_waypoints(paper_sim):
    run = run_method(with_changes(paper_sim, scenario__iterations=2), "adam")
    first = run.records[0].summary
    assert first.waypoints_moved > 0
    assert np.array_equal(first.next_waypoints, first.waypoints_star)
    assert np.array_equal(run.records[1].summary.waypoints, first.waypoints_star)


def test_no_learning_keeps_the_reference(paper_sim):
    run = run_method(with_changes(paper_sim, scenario__iterations=2), "none")
    assert np.array_equal(run.records[1].summary.waypoints, run.records[0].summary.waypoints)
    assert run.records[0].summary.waypoints_added == 0


@pytest.mark.parametrize("lam,k,rho", [(0.015, 10.0, 0.85), (0.25, 10.0, 1.5), (0.1, 20.0, 1.0)])
def test_ilc_contraction_scalar_is_abs_one_minus_lambda_k(lam, k, rho):
    from wpl_mbd.learning.ilc import ilc_contraction

    assert ilc_contraction(lam, k) == pytest.approx(rho)


def test_ilc_contraction_of_a_coupled_stiffness_is_the_spectral_radius():
    from wpl_mbd.learning.ilc import ilc_contraction

    k = np.array([[10.0, 6.0], [6.0, 10.0]])  # eigenvalues 4 and 16
    assert ilc_contraction(0.1, k) == pytest.approx(max(abs(1 - 0.4), abs(1 - 1.6)))
