"""Multi-rate co-simulation (issue 10): components with their own communication step.

Expected values are worked out by hand from the hold semantics (module docstring of
wpl_mbd.cosim.master) or come from the same system run at one rate.
"""

from pathlib import Path

import numpy as np
import pytest

from wpl_mbd.assembly import load_system
from wpl_mbd.components.protocol import Component, ComponentDescription, Port
from wpl_mbd.config import models_dir
from wpl_mbd.cosim import Connection, Master, System
from wpl_mbd.errors import ConfigError, ConnectionError_, WplError

SYSTEMS = models_dir() / "systems"


class Logged(Component):
    """Records every set_inputs and do_step call."""

    def __init__(self, name, inputs, outputs, feedthrough):
        super().__init__(name)
        self.description = ComponentDescription(
            "logged",
            tuple(Port(n, "m") for n in inputs),
            tuple(Port(n, "m") for n in outputs),
            feedthrough=frozenset(feedthrough),
        )
        self.u = {n: 0.0 for n in inputs}
        self.sets, self.steps = [], []

    def initialize(self, t0):
        pass

    def set_inputs(self, values):
        self.sets.append(dict(values))
        self.u.update(values)

    def do_step(self, t, h):
        self.steps.append((round(t, 12), round(h, 12)))


class Gain(Logged):
    """y = k u (feedthrough)."""

    def __init__(self, name, k):
        super().__init__(name, ["u"], ["y"], {("u", "y")})
        self.k = k

    def get_outputs(self):
        return {"y": self.k * self.u["u"]}


class Sum(Logged):
    """y = a + b (feedthrough from both)."""

    def __init__(self, name):
        super().__init__(name, ["a", "b"], ["y"], {("a", "y"), ("b", "y")})

    def get_outputs(self):
        return {"y": self.u["a"] + self.u["b"]}


class Integrator(Logged):
    """x_{n+1} = x_n + h u_n, y = x (no feedthrough)."""

    def __init__(self, name, x0=1.0):
        super().__init__(name, ["u"], ["y"], set())
        self.x = x0

    def get_outputs(self):
        return {"y": self.x}

    def do_step(self, t, h):
        super().do_step(t, h)
        self.x += h * self.u["u"]


class Ramp(Logged):
    """y_k = k + 1 at base step k (no inputs)."""

    def __init__(self, name):
        super().__init__(name, [], ["y"], set())
        self.k = 0

    def get_outputs(self):
        return {"y": float(self.k + 1)}

    def do_step(self, t, h):
        super().do_step(t, h)
        self.k += 1


def test_a_slow_gain_in_feedback_holds_its_output_between_its_points():
    # integrator (every step) <- gain k = -1 (every 2nd step): x_{k+1} = x_k - h x_{2 floor(k/2)}
    # h = 0.1: x_{2j} = 0.8^j, x_{2j+1} = 0.9 * 0.8^j
    i, g = Integrator("i"), Gain("g", -1.0)
    system = System([i, g], [Connection("i.y", "g.u"), Connection("g.y", "i.u")])
    master = Master(system, 0.1, multiples={"g": 2})
    master.initialize()
    master.run(6)
    expected = [0.8 ** (k // 2) * (0.9 if k % 2 else 1.0) for k in range(6)]
    assert master.recorder["i.y"].tolist() == pytest.approx(expected, rel=1e-12)
    # the gain's output is held for its reader and in the record: -x at the last even step;
    # Master.values reads the last point by name (held outputs as held)
    assert master.values["g"]["y"] == pytest.approx(-expected[4]) and list(master.values["i"]) == ["y"]
    assert master.values["i"]["y"] == pytest.approx(expected[5], rel=1e-12)
    assert master.recorder["g.y"].tolist() == pytest.approx([-expected[2 * (k // 2)] for k in range(6)], rel=1e-12)
    # the slow component is set and stepped at its points only, by its own step
    assert g.steps == [(0.0, 0.2), (0.2, 0.2), (0.4, 0.2)]
    assert [s["u"] for s in g.sets[1:]] == pytest.approx([1.0, 0.8, 0.64])  # [0] is initialisation
    assert i.steps == [(round(0.1 * k, 12), 0.1) for k in range(6)]
    # the fast integrator's input comes from the slow gain: set again only after the gain's points
    assert [s["u"] for s in i.sets] == pytest.approx([-1.0, -1.0, -0.8, -0.64])  # init, k = 0, 2, 4


def test_an_algebraic_loop_through_the_slow_component_is_refused_at_any_rate():
    conns = [Connection("r.y", "f.a"), Connection("f.y", "s.u"), Connection("s.y", "f.b")]
    with pytest.raises(ConnectionError_, match=r"algebraic loop: .*s\.y.*delayed = true"):
        System([Ramp("r"), Sum("f"), Gain("s", 0.5)], conns)


def test_a_delayed_connection_from_the_slow_component_carries_its_held_output():
    # f = r + s (s delayed), s = 0.5 f every 2nd step. s before the exchange at k: 0 at k = 0,
    # then the value of s's last point before k. By hand:
    # k=0: f = 1 + 0 = 1, s = 0.5;  k=1: f = 2 + 0.5 = 2.5 (s held);  k=2: f = 3 + 0.5 = 3.5, s = 1.75
    # k=3: f = 4 + 1.75 = 5.75;  k=4: f = 5 + 1.75 = 6.75, s = 3.375;  k=5: f = 6 + 3.375 = 9.375
    conns = [Connection("r.y", "f.a"), Connection("f.y", "s.u"), Connection("s.y", "f.b", delayed=True)]
    system = System([Ramp("r"), Sum("f"), Gain("s", 0.5)], conns)
    master = Master(system, 1.0, multiples={"s": 2})
    master.initialize()
    master.run(6)
    assert master.recorder["f.y"].tolist() == [1.0, 2.5, 3.5, 5.75, 6.75, 9.375]
    assert master.recorder["s.y"].tolist() == [0.5, 0.5, 1.75, 1.75, 3.375, 3.375]


def test_a_delayed_connection_into_the_slow_component_carries_the_previous_base_step():
    # s.u <- f.y delayed: s at k reads f at k - 1 (0 at k = 0); f = r + s.
    # k=0: s = 0, f = 1;  k=1: f = 2 + 0 = 2;  k=2: s = 0.5 * 2 = 1, f = 3 + 1 = 4;  k=3: f = 5
    # k=4: s = 0.5 * 5 = 2.5, f = 7.5;  k=5: f = 8.5
    conns = [Connection("r.y", "f.a"), Connection("f.y", "s.u", delayed=True), Connection("s.y", "f.b")]
    system = System([Ramp("r"), Sum("f"), Gain("s", 0.5)], conns)
    assert system.order.index("s") < system.order.index("f")
    master = Master(system, 1.0, multiples={"s": 2})
    master.initialize()
    master.run(6)
    assert master.recorder["f.y"].tolist() == [1.0, 2.0, 4.0, 5.0, 7.5, 8.5]
    assert master.recorder["s.y"].tolist() == [0.0, 0.0, 1.0, 1.0, 2.5, 2.5]


def test_the_recorder_states_its_rate_and_records_every_n_base_steps():
    system = System([Ramp("r"), Gain("s", 2.0)], [Connection("r.y", "s.u")])
    master = Master(system, 0.01, record_every=3, multiples={"s": 2})
    assert master.recorder.step_s == pytest.approx(0.03)
    master.initialize()
    master.run(7)
    # s = 2 r at s's points (even k), held in between: r = k + 1
    assert master.recorder["time_s"].tolist() == pytest.approx([0.0, 0.03, 0.06])
    assert master.recorder["s.y"].tolist() == [2.0, 2.0 * 3, 2.0 * 7]  # k = 0, 3 (held from 2), 6


@pytest.mark.parametrize(
    "multiples,message",
    [
        ({"x": 2}, "multiples: unknown component 'x'"),
        ({"s": 0}, "multiples.s = 0: the communication step of 's' must be an integer multiple >= 1"),
        ({"s": 1.5}, "multiples.s = 1.5"),
    ],
)
def test_bad_multiples_are_refused(multiples, message):
    system = System([Ramp("r"), Gain("s", 2.0)], [Connection("r.y", "s.u")])
    with pytest.raises(WplError, match=message):
        Master(system, 0.01, multiples=multiples)


def _system_file(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "system.toml"
    path.write_text(text)
    return path


FMU_ONLY = """
[system]
name = "two-rate"
description = "msd human at 1 kHz, FT sensor at 100 Hz"
step_s = 0.001
stop_time_s = 0.5

[components.human]
kind = "fmu"
model = "msd_human"
parameters = {{ stiffness_N_per_m = 250.0, damping_N_s_per_m = 25.0, period_s = 8.0, seed = 7 }}

[components.sensor]
kind = "fmu"
model = "ft_sensor"
{sensor_step}
parameters = {{ noise_sigma_N = 0.2, seed = 42, bias_x_N = 0.5, delay_s = 0.01, sample_rate_Hz = 100.0 }}

[[connections]]
from = "human.force_{{axis}}_N"
to = "sensor.force_{{axis}}_N"
"""


def test_a_step_that_is_not_a_multiple_of_the_base_step_is_refused_naming_file_key_value(tmp_path):
    path = _system_file(tmp_path, FMU_ONLY.format(sensor_step="step_s = 0.0025"))
    with pytest.raises(ConfigError) as info:
        load_system(path)
    assert str(info.value) == (
        f"{path}: components.sensor.step_s = 0.0025: an integer multiple of system.step_s "
        "= 0.001 s (0.001, 0.002, 0.003, ... s)"
    )


def test_the_fmu_only_two_rate_system_equals_the_one_rate_run(tmp_path):
    # The sensor samples F(t_k - delay_s) at t_k = k / 100 Hz and holds it; with delay_s a multiple
    # of 10 ms, F is read at points where both runs gave it the human's force, so both runs
    # give the same samples and the same held output at every base step (rounding only).
    runs = {}
    for label, step in (("one", ""), ("two", "step_s = 0.01")):
        built = load_system(_system_file(tmp_path, FMU_ONLY.format(sensor_step=step)))
        assert built.spec.multiples()["sensor"] == (10 if step else 1)
        master = built.master()
        assert all(slot.array for slot in master._all)  # both FMUs exchange by position
        master.initialize()
        master.run(500)
        master.finish()
        master.terminate()
        runs[label] = master.recorder
    one, two = runs["one"], runs["two"]
    assert one.columns == two.columns and len(one) == len(two) == 501
    for a in "xyz":
        np.testing.assert_allclose(
            two[f"sensor.measured_force_{a}_N"], one[f"sensor.measured_force_{a}_N"], rtol=0, atol=1e-12
        )
        np.testing.assert_array_equal(two[f"human.force_{a}_N"], one[f"human.force_{a}_N"])
    # and it is held: the sensor output changes only at its 10 ms points
    changes = np.flatnonzero(np.diff(two["sensor.measured_force_y_N"])) + 1
    assert changes.size > 10 and np.all(changes % 10 == 0)


def test_a_two_rate_system_is_refused_by_the_ssp_export_with_the_reason(tmp_path):
    from wpl_mbd.cosim.ssp import export_ssp

    path = _system_file(tmp_path, FMU_ONLY.format(sensor_step="step_s = 0.01"))
    with pytest.raises(ConfigError) as info:
        export_ssp(load_system(path), tmp_path / "x.ssp")
    message = str(info.value)
    assert message.startswith(f"{path}: components.sensor.step_s = 0.01: SSP 1.0 cannot express")
    assert "fmpy.ssp.simulate_ssp steps every FMU with one step_size" in message
    assert not (tmp_path / "x.ssp").exists()
    # the same system at one rate (step_s = the base step) exports
    path = _system_file(tmp_path, FMU_ONLY.format(sensor_step="step_s = 0.001"))
    assert export_ssp(load_system(path), tmp_path / "y.ssp").is_file()


def test_the_controller_plans_in_its_own_step():
    built = load_system(SYSTEMS / "paper-experiment.toml")
    assert built.spec.multiples() == {"controller": 10, "robot": 1, "human": 1, "sensor": 10}
    assert built.controller.h == pytest.approx(0.01)
    assert load_system(SYSTEMS / "paper-experiment.toml", base_rate=True).controller.h == pytest.approx(0.001)


def test_paper_experiment_multi_rate_agrees_with_the_1khz_run_before_the_first_path_point():
    """0.75 s, before the first path point (spacing / speed = 0.014 m / 0.0175 m/s = 0.8 s), so
    no learning event. What differs: the controller's reference is held for T_c = 10 ms, so it
    lags the 1 kHz one by at most v T_c = 0.175 mm (v = 0.0175 m/s), and its velocity steps
    to v one T_c later at the start. Tolerances from that: hand position within v T_c; measured
    force within the contact damping times v (50 N s/m x 0.0175 m/s = 0.875 N) during the start
    (t <= 0.2 s), then within K_p v T_c (500 N/m x 0.175 mm = 0.0875 N) plus one sensor quantum
    (0.01 N)."""
    runs = {}
    for base in (True, False):
        built = load_system(SYSTEMS / "paper-experiment.toml", base_rate=base)
        master = built.master(record_every=1)
        master.initialize()
        master.run(750)
        master.terminate()
        runs[base] = master.recorder
    one, multi = runs[True], runs[False]
    v_tc = 0.0175 * 0.01
    t = one["time_s"]
    for a in "xyz":
        assert np.abs(multi[f"robot.pos_{a}_m"] - one[f"robot.pos_{a}_m"]).max() <= v_tc
        df = np.abs(multi[f"sensor.measured_force_{a}_N"] - one[f"sensor.measured_force_{a}_N"])
        assert df[t <= 0.2].max() <= 50.0 * 0.0175
        assert df[t > 0.2].max() <= 500.0 * v_tc + 0.01 + 1e-9
    # and they are not the same run: the reference is held in the multi-rate one
    assert np.abs(multi["controller.ref_pos_x_m"] - one["controller.ref_pos_x_m"]).max() > 0.5 * v_tc
