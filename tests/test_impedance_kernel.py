"""The compiled impedance law (``impedance_kernel``) against the numpy law it replaces in the
1 kHz loop (``DartSawyer._law``, itself checked against a plain implementation in
``test_dart_sawyer``), against numpy's clip and maximum, and at its failure statuses.

States: seeded random joint angles and speeds around the start pose, so the law runs where the
arm works (J well conditioned) and at speeds well beyond the paper's.
"""

from __future__ import annotations

import numpy as np
import pytest

from wpl_mbd.components.dart_sawyer import DartSawyer
from wpl_mbd.components.impedance_kernel import (
    NOT_FINITE,
    NOT_POSITIVE_DEFINITE,
    OK,
    SATURATED,
    hand_outputs,
    impedance_torque,
)
from wpl_mbd.errors import ComponentError

RNG_SEED = 20261215


@pytest.fixture(scope="module", params=["tracking", "compliant"])
def robot(request):
    r = DartSawyer("robot", mode=request.param, stiffness_xy_N_per_m=800.0)
    r.initialize(0.0)
    r.set_inputs(
        {
            "ref_pos_x_m": 0.02,
            "ref_pos_y_m": 0.47,
            "ref_pos_z_m": 0.003,
            "ref_vel_x_m_per_s": 0.05,
            "ref_vel_y_m_per_s": -0.02,
            "ref_acc_x_m_per_s2": 0.3,
            "meas_force_x_N": 2.0,
            "meas_force_y_N": -1.5,
            "meas_force_z_N": 0.4,
        }
    )
    r.do_step(0.0, 0.001)  # computes the held terms
    return r


def _states(robot, n):
    """(state, kernel queries) at n seeded states set on the component's own skeleton."""
    rng = np.random.default_rng(RNG_SEED)
    skel, hand, frame = robot._skel, robot._hand, robot._frame
    for _ in range(n):
        skel.setPositions(robot.q_start + rng.uniform(-0.3, 0.3, 7))
        skel.setVelocities(rng.uniform(-1.0, 1.0, 7))
        state = robot._read_state()
        queries = (skel.getMassMatrix(), hand.getJacobianClassicDeriv(frame), skel.getCoriolisAndGravityForces())
        yield state, queries


def _kernel(robot, state, queries, limits=None, max_abs=None):
    limits = np.full(7, np.inf) if limits is None else limits
    max_abs = np.zeros(7) if max_abs is None else max_abs
    return impedance_torque(
        *state, *queries, robot._kernel_held, robot._pose_gain, robot._kernel_gains, limits, max_abs
    )


def test_compiled_law_equals_the_numpy_law_to_rounding(robot):
    worst = 0.0
    for state, queries in _states(robot, 50):
        tau, status = _kernel(robot, state, queries)
        expected = robot._law(state, *robot._law_held)  # DART's getInvMassMatrix + inverse dynamics
        assert status == OK
        worst = max(worst, float(np.max(np.abs(tau - expected)) / np.max(np.abs(expected))))
    assert worst < 1e-10  # different summation orders and factorisations only


def test_clip_and_running_maximum_are_numpys(robot):
    state, queries = next(_states(robot, 1))
    free, _ = _kernel(robot, state, queries)
    limits = 0.5 * np.abs(free)  # every joint saturates ...
    limits[0] = 2.0 * abs(free[0])  # ... but the first
    max_abs = np.array([1e3, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    tau, status = _kernel(robot, state, queries, limits, max_abs)
    assert status == SATURATED
    np.testing.assert_array_equal(tau, np.clip(free, -limits, limits))
    np.testing.assert_array_equal(max_abs, np.maximum([1e3, 0, 0, 0, 0, 0, 0], np.abs(tau)))


def test_not_finite_and_not_positive_definite_statuses(robot):
    state, queries = next(_states(robot, 1))
    mass, djac, cg = queries
    bad_cg = cg.copy()
    bad_cg[3] = np.nan
    max_abs = np.zeros(7)
    tau, status = _kernel(robot, state, (mass, djac, bad_cg), np.full(7, 100.0), max_abs)
    assert status == NOT_FINITE and np.isnan(tau[3])
    assert not max_abs.any()  # untouched
    indefinite = mass.copy()
    indefinite[2, 2] = -1.0
    assert _kernel(robot, state, (indefinite, djac, cg))[1] == NOT_POSITIVE_DEFINITE
    singular_jac = state[2].copy()
    singular_jac[4] = 0.0  # a zero row: row and column 4 of J M^-1 J^T are exactly 0
    assert _kernel(robot, (state[0], state[1], singular_jac, state[3]), queries)[1] == NOT_POSITIVE_DEFINITE


def test_component_falls_back_to_the_lu_law_when_cholesky_fails(robot):
    state = robot._state
    expected = np.clip(robot._law(state, *robot._law_held), -robot.effort_limits, robot.effort_limits)
    max_abs = np.zeros(7)
    tau = robot._irregular_torque(0.0, state, np.full(7, np.nan), NOT_POSITIVE_DEFINITE, max_abs)
    np.testing.assert_array_equal(tau, expected)
    np.testing.assert_array_equal(max_abs, np.abs(expected))
    with pytest.raises(ComponentError, match="control law torque is not finite"):
        robot._irregular_torque(0.0, state, np.full(7, np.nan), NOT_FINITE, max_abs)


def test_hand_outputs_are_position_minus_origin_linear_velocity_and_angles(robot):
    for state, _ in _states(robot, 5):
        q, dq, jac, pose = state
        out = hand_outputs(*state, robot.origin)
        np.testing.assert_allclose(out[:3], pose[:3, 3] - robot.origin, rtol=0, atol=1e-15)
        np.testing.assert_allclose(
            out[3:6], np.array(robot._hand.getLinearVelocity(robot._frame, robot._frame)), rtol=0, atol=1e-12
        )
        np.testing.assert_array_equal(out[6:], q)


def _python(code: str) -> str:
    import subprocess
    import sys

    from conftest import pace_for

    # numba compiles the law in the child: a bound of the machine's measured pace (about 300 s when idle)
    bound = 600 * pace_for(__name__)
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=bound)
    assert done.returncode == 0, done.stderr
    return done.stdout


def test_initialize_compiles_the_loops_signatures_so_the_first_step_compiles_nothing():
    out = _python(
        "from wpl_mbd.components.dart_sawyer import DartSawyer\n"
        "from wpl_mbd.components.impedance_kernel import impedance_torque, hand_outputs\n"
        "r = DartSawyer('robot'); r.initialize(0.0)\n"
        "before = (len(impedance_torque.signatures), len(hand_outputs.signatures))\n"
        "r.set_inputs({'ref_pos_x_m': 0.0, 'ref_pos_y_m': 0.5, 'ref_pos_z_m': 0.0, 'ext_force_x_N': 1.0})\n"
        "r.do_step(0.0, 0.001); r.output_values(); r.get_outputs()\n"
        "print(before, (len(impedance_torque.signatures), len(hand_outputs.signatures)))\n"
    )
    assert out.split() == ["(1,", "1)", "(1,", "1)"]


def test_without_a_writable_cache_the_law_is_compiled_in_process():
    """numba's ``cache=True`` raises RuntimeError where no cache folder is writable (a read-only
    install without a home); the kernel then compiles without caching."""
    out = _python(
        "import numba\n"
        "real = numba.njit\n"
        "def njit(*a, cache=False, **k):\n"
        "    if cache:\n"
        "        raise RuntimeError(\"cannot cache function 'f': no locator available for file 'x'\")\n"
        "    return real(*a, **k)\n"
        "numba.njit = njit\n"
        "import numpy as np\n"
        "from wpl_mbd.components import impedance_kernel as k\n"
        "q = np.arange(7.0); pose = np.eye(4); pose[:3, 3] = (1, 2, 3)\n"
        "jac = np.ones((6, 7))\n"
        "print(k.hand_outputs(q, np.ones(7), jac, pose, np.zeros(3)).tolist()[:6], k.hand_outputs._cache.__class__.__name__)\n"
    )
    assert out.split("]")[0] == "[1.0, 2.0, 3.0, 7.0, 7.0, 7.0"
    assert "NullCache" in out
