"""Path geometry and metrics against closed forms and brute force."""

import numpy as np
import pytest

from wpl_mbd.evaluation.metrics import iterations_to_converge, path_errors
from wpl_mbd.geometry import SinusoidPath

SINE = SinusoidPath(0.2, 10 * np.pi / 3, 4 * np.pi / 3, 0.44, -0.7, -0.1, 0.0)


def brute_nearest(path, pos, n=2_000_001):
    s = np.linspace(path.x_start_m, path.x_end_m, n)
    d = np.hypot(s - pos[0], path.y(s) - pos[1])
    return s[np.argmin(d)], d.min()


def test_path_error_of_a_flat_path_is_the_offset():
    flat = SinusoidPath(0.0, 1.0, 0.0, 0.5, 0.0, 1.0, 0.0)
    pts = np.array([[0.3, 0.6, 0.0], [0.7, 0.45, 0.0], [1.5, 0.5, 0.0]])
    assert path_errors(pts, flat) == pytest.approx([0.1, 0.05, 0.5])  # the last: beyond the end point


def test_path_error_and_nearest_point_match_brute_force():
    rng = np.random.default_rng(7)
    pts = np.column_stack([rng.uniform(-0.7, -0.1, 20), rng.uniform(0.2, 0.7, 20), np.zeros(20)])
    errs = path_errors(pts, SINE)
    for p, e in zip(pts, errs):
        s, d = brute_nearest(SINE, p)
        assert e == pytest.approx(d, abs=1e-7)
        nearest = SINE.nearest_point(p)
        assert np.linalg.norm(nearest - p) == pytest.approx(d, abs=1e-7)


def test_same_x_point_clamps_to_the_path():
    assert SINE.same_x_point(np.array([-0.9, 0.0, 0.3])).tolist() == pytest.approx([-0.7, 0.44, 0.0])


def rows(eps, err):
    return [{"iteration": i + 1, "force_function": e, "mean_path_error_m": p} for i, (e, p) in enumerate(zip(eps, err))]


def test_iterations_to_converge_needs_the_criterion_to_hold_from_then_on():
    r = rows([5.0, 0.0, 1.0, 0.0, 0.0], [0.1, 0.02, 0.012, 0.01, 0.02])
    assert iterations_to_converge(r, "force_function_zero", 0.015) == 4
    assert iterations_to_converge(r, "mean_path_error", 0.015) is None
    assert iterations_to_converge(rows([1.0], [0.0]), "force_function_zero", 0.015) is None
