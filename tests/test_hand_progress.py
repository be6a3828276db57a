"""planner.progress = "hand": the measured hand's progress along P_0 -> P_N moves the reference.

The reference is the point of the current segment at the hand's progress sigma = p . e; a re-plan
with less than half a path-point spacing of progress left makes P* final where it is, so the
iteration lasts as long as the hand takes, whatever Adam does, and the waypoints Adam moved are
W_t*, which Eq. 12 turns into W_{t+1}.
"""

from __future__ import annotations

import numpy as np
import pytest

from wpl_mbd.assembly.from_scenario import make_controller
from wpl_mbd.components.planner import HandProgressPlanner
from wpl_mbd.config import load_scenario, resolve_scenario
from wpl_mbd.errors import ConfigError
from wpl_mbd.learning.ilc import ilc_update


def test_reference_follows_the_hand_progress_and_marks_path_points():
    p = HandProgressPlanner(spacing_m=0.01, step_s=0.1, position=np.zeros(3), direction=np.array([2.0, 0.0, 0.0]))
    p.plan(np.array([0.04, 0.02, 0.0]))  # 4 parts of 0.01 in x, the reference rises 0.5 m per m of x
    hits = []
    for x, y in [(0.005, 0.3), (0.012, -0.2), (0.008, 0.0), (0.0301, 0.0), (0.05, 1.0), (0.06, 0.0)]:
        hits.append(p.advance(np.array([x, y, 0.0])))
        if x == 0.005:
            assert np.allclose(p.position, [0.005, 0.0025, 0.0]) and np.allclose(p.velocity, [0.05, 0.025, 0.0])
        if x == 0.008:  # the hand went back: the reference does not
            assert np.allclose(p.position, [0.012, 0.006, 0.0]) and not p.velocity.any()
    # path points at sigma = 0.01 (crossed at 0.012), 0.03 (at 0.0301: parts 2 and 3 crossed at once), the end
    assert hits == [False, True, False, True, True, False]
    assert p.segment_done and np.allclose(p.position, [0.04, 0.02, 0.0])  # never past the end


def test_segment_ends_within_the_tolerance_and_a_passed_segment_ends_at_once():
    p = HandProgressPlanner(0.01, 0.1, np.zeros(3), np.array([1.0, 0.0, 0.0]), tolerance_m=1e-4)
    p.plan(np.array([0.01, 0.0, 0.0]))
    assert p.advance(np.array([0.00991, 0.0, 0.0])) and p.segment_done  # 0.09 mm short: reached, exactly on E
    assert np.array_equal(p.position, [0.01, 0.0, 0.0])
    p.plan(np.array([0.005, 0.1, 0.0]))  # the hand is past this end already (sigma(E) < sigma(S))
    assert p.advance(np.array([0.02, 0.0, 0.0])) and p.segment_done
    assert np.array_equal(p.position, [0.01, 0.0, 0.0]) and not p.velocity.any()  # no jump back


def drive(controller, hand_at, force, t_end, h):
    """Step the controller alone: the hand at hand_at(t), a constant measured force; returns the reference."""
    controller.set_inputs(
        {
            **dict(zip(("pos_x_m", "pos_y_m", "pos_z_m"), hand_at(0.0))),
            **dict(zip(("force_x_N", "force_y_N", "force_z_N"), force)),
        }
    )
    controller.initialize(0.0)
    refs = []
    for i in range(int(round(t_end / h))):
        t = i * h
        controller.set_inputs(
            {
                **dict(zip(("pos_x_m", "pos_y_m", "pos_z_m"), hand_at(t))),
                **dict(zip(("force_x_N", "force_y_N", "force_z_N"), force)),
            }
        )
        out = controller.get_outputs()
        refs.append([out["ref_pos_x_m"], out["ref_pos_y_m"]])
        controller.do_step(t, h)
        if controller.terminate_requested():
            break
    return np.array(refs)


def scenario(progress):
    """paper-experiment with ``progress``; while the hand drives, a path point per 0.014 m of its progress."""
    s = load_scenario("paper-experiment")
    planner = s.planner.model_copy(update={"progress": progress, "hand_path_point_spacing_m": 0.014})
    return s.model_copy(update={"planner": planner, "scenario": s.scenario.model_copy(update={"iterations": 1})})


def test_the_hand_sets_the_period_and_adams_waypoints_go_to_the_ilc():
    """Hand along y = 0.5 at 0.05 m/s in x, a constant lateral force of 5 N > f_tau = 2 N (only y is
    learned): each of the 40 waypoints after P_0 gets one Adam step, alpha sign(F) = +0.015 m in y
    (iteration 1, docs/paper-notes.md 4), made final at its path point. The iteration ends when the
    hand reaches x = 0.56: 0.56 / 0.05 = 11.2 s."""
    speed, h = 0.05, 0.01
    c = make_controller(scenario("hand"), "proposed", h)
    drive(c, lambda t: (speed * t, 0.5, 0.0), (0.0, 5.0, 0.0), 20.0, h)
    (record,) = c.records
    assert record.period_s == pytest.approx(0.56 / speed, abs=1.5 * h)
    s = record.summary
    expected_star = s.waypoints.copy()
    expected_star[1:, 1] += 0.015
    assert s.waypoints_added == 40 and np.allclose(s.waypoints_star, expected_star, atol=1e-9)
    assert np.allclose(s.forces[1:], [0.0, 5.0, 0.0])  # F_h at each waypoint's path point (arrival)
    assert np.allclose(s.next_waypoints, ilc_update(expected_star, s.forces, 0.005))  # Eq. 12 on Adam's W*
    out = c.get_outputs()  # finished: the reference stays at the end the hand brought it to
    assert (out["ref_pos_x_m"], out["ref_pos_y_m"]) == pytest.approx((0.56, 0.5), abs=1e-9)


def test_planner_progress_is_held_back_by_the_re_plans():
    """The same inputs with progress = "planner" (the default behaviour): each Adam re-plan starts a
    lateral segment at 0.0175 m/s from the hand, so P_N is not reached in the 11.2 s the hand takes."""
    c = make_controller(scenario("planner"), "proposed", 0.01)
    drive(c, lambda t: (0.05 * t, 0.5, 0.0), (0.0, 5.0, 0.0), 11.2 * 3, 0.01)
    assert not c.records or c.records[0].period_s > 3 * 11.2


def test_hand_first_uses_the_hand_in_iteration_1_only():
    c = make_controller(
        scenario("hand_first").model_copy(
            update={"scenario": load_scenario("paper-experiment").scenario.model_copy(update={"iterations": 2})}
        ),
        "proposed",
        0.01,
    )
    c.initialize(0.0)
    assert c.hand is not None and c.reference is c.hand
    c._begin_iteration(1.0)  # iteration 2
    assert c.hand is None and c.reference is c.planner


def test_progress_key_is_checked_and_absent_means_planner(tmp_path):
    text = resolve_scenario("paper-experiment").read_text()
    bad = tmp_path / "bad.toml"
    bad.write_text(text.replace('progress = "planner"', 'progress = "human"'))
    with pytest.raises(ConfigError, match=r"planner\.progress.*human"):
        load_scenario(bad)
    plain = tmp_path / "plain.toml"  # a scenario written before the key: the planner moves the reference
    plain.write_text("\n".join(line for line in text.splitlines() if not line.startswith("progress =")))
    assert load_scenario(plain).planner.progress == "planner"
    bad.write_text(text.replace('progress = "planner"', 'progress = "hand"'))
    with pytest.raises(ConfigError, match=r"planner.*hand_path_point_spacing_m is required with progress = 'hand'"):
        load_scenario(bad)


def test_the_leader_system_file_builds_with_the_leading_human_and_hand_first():
    from wpl_mbd.assembly import load_system
    from wpl_mbd.config import models_dir

    built = load_system(models_dir() / "systems" / "paper-experiment-leader.toml")
    assert built.controller.progress == "hand_first" and built.controller.hand_spacing == 0.002
    human = built.system.components["human"]
    human.initialize(0.0)
    try:
        assert human.get_variables(["progression_mode", "lead_scope", "period_spread"]) == {
            "progression_mode": 2.0,
            "lead_scope": 0.0,
            "period_spread": 0.0,
        }
        assert human.get_variables(["iteration_period_s"])["iteration_period_s"] == pytest.approx(32.49, abs=0.005)
    finally:
        human.terminate()
