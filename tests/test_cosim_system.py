"""System validation (names, causality, units, required inputs, loops) and the master's semantics."""

import pytest

from wpl_mbd.components.protocol import Component, ComponentDescription, Port
from wpl_mbd.cosim import Connection, Master, System
from wpl_mbd.errors import ComponentError, ConnectionError_


class Gain(Component):
    """y = k u (direct feedthrough)."""

    def __init__(self, name, k=2.0, unit="m"):
        super().__init__(name)
        self.description = ComponentDescription(
            "gain", (Port("u", unit),), (Port("y", unit),), feedthrough=frozenset({("u", "y")})
        )
        self.k, self.u = k, 0.0

    def initialize(self, t0):
        pass

    def set_inputs(self, values):
        self.u = values.get("u", self.u)

    def get_outputs(self):
        return {"y": self.k * self.u}

    def do_step(self, t, h):
        pass


class Integrator(Component):
    """x' = u, y = x (no feedthrough), forward Euler over a step; fails after ``fail_after_s``."""

    def __init__(self, name, x0=1.0, fail_after_s=None):
        super().__init__(name)
        self.description = ComponentDescription("int", (Port("u", "m"),), (Port("y", "m"),), feedthrough=frozenset())
        self.x, self.u, self.fail = x0, 0.0, fail_after_s

    def initialize(self, t0):
        pass

    def set_inputs(self, values):
        self.u = values.get("u", self.u)

    def get_outputs(self):
        return {"y": self.x}

    def do_step(self, t, h):
        if self.fail is not None and t >= self.fail:
            raise RuntimeError("model blew up")
        self.x += h * self.u


def test_feedback_through_an_integrator_is_forward_euler_exactly():
    # u = -k x via a gain: x_{n+1} = (1 - k h) x_n
    sys = System([Gain("g", -3.0), Integrator("i")], [Connection("i.y", "g.u"), Connection("g.y", "i.u")])
    assert sys.order == ["i", "g"]
    master = Master(sys, 0.1)
    master.initialize()
    master.run(5)
    assert master.recorder["i.y"].tolist() == pytest.approx([0.7**n for n in range(5)])


def test_algebraic_loop_is_reported_with_its_ports():
    sys_conns = [Connection("a.y", "b.u"), Connection("b.y", "a.u")]
    with pytest.raises(ConnectionError_) as info:
        System([Gain("a"), Gain("b")], sys_conns, file="sys.toml")
    assert str(info.value) == (
        "sys.toml: algebraic loop: a.y -> b.y -> a.y; break it by marking one connection "
        "in the loop `delayed = true` in the system file"
    )


def test_a_delayed_connection_breaks_the_loop_with_the_previous_value():
    sys = System(
        [Gain("a", 0.5), Gain("b", 1.0), Integrator("src", x0=1.0)],
        [Connection("src.y", "a.u"), Connection("a.y", "b.u"), Connection("b.y", "src.u", delayed=True)],
    )
    master = Master(sys, 1.0)
    master.initialize()
    master.run(3)
    # src.u at step n is b.y of step n-1 (0 before the first step): x = 1, 1 + 0, 1 + 0.5
    assert master.recorder["src.y"].tolist() == [1.0, 1.0, 1.5]


@pytest.mark.parametrize(
    "conn,message",
    [
        (Connection("x.y", "g.u"), "connection x.y -> g.u: unknown component 'x'; components are ['g', 'i']"),
        (
            Connection("i.u", "g.u"),
            "connection i.u -> g.u: 'i.u' is an input of 'i'; a connection starts at an output: ['y']",
        ),
        (
            Connection("i.y", "g.v"),
            "connection i.y -> g.v: 'g.v' is not a port of 'g'; a connection ends at an input: ['u']",
        ),
    ],
)
def test_bad_connections_name_the_connection(conn, message):
    with pytest.raises(ConnectionError_) as info:
        System([Gain("g"), Integrator("i")], [conn, Connection("g.y", "i.u")])
    assert str(info.value) == message


def test_unit_mismatch_is_rejected_naming_both_ends():
    with pytest.raises(ConnectionError_) as info:
        System([Gain("g", unit="N"), Integrator("i")], [Connection("i.y", "g.u"), Connection("g.y", "i.u")])
    assert str(info.value) == "connection i.y -> g.u: unit mismatch: 'i.y' is in 'm', 'g.u' in 'N'"


def test_unconnected_required_input_and_double_feed():
    with pytest.raises(ConnectionError_) as info:
        System([Gain("g"), Integrator("i")], [Connection("i.y", "g.u")])
    assert str(info.value) == "required input 'i.u' (m) is not connected"
    with pytest.raises(ConnectionError_, match="input 'g.u' is already fed by 'i.y'"):
        System(
            [Gain("g"), Integrator("i"), Integrator("j")],
            [Connection("i.y", "g.u"), Connection("j.y", "g.u"), Connection("g.y", "i.u"), Connection("g.y", "j.u")],
        )


def test_a_failing_component_is_named_and_the_record_is_kept():
    sys = System(
        [Gain("g", -1.0), Integrator("i", fail_after_s=0.25)], [Connection("i.y", "g.u"), Connection("g.y", "i.u")]
    )
    master = Master(sys, 0.1)
    master.initialize()
    with pytest.raises(ComponentError) as info:
        master.run(10)
    assert str(info.value) == "component 'i' at t = 0.3 s: RuntimeError: model blew up"
    assert len(master.recorder) == 4  # t = 0, 0.1, 0.2, 0.3 were recorded before the failure


class Signal(Component):
    """y = values[k] at point k (no inputs); asks to stop after ``stop_after`` steps."""

    def __init__(self, name, values, stop_after=None):
        super().__init__(name)
        self.description = ComponentDescription("signal", (), (Port("y", "m"),), feedthrough=frozenset())
        self.values, self.k, self.stop_after = list(values), 0, stop_after

    def initialize(self, t0):
        self.k = 0

    def set_inputs(self, values):
        pass

    def get_outputs(self):
        return {"y": self.values[self.k]}

    def do_step(self, t, h):
        self.k += 1

    def terminate_requested(self):
        return self.stop_after is not None and self.k >= self.stop_after


@pytest.mark.parametrize("bad", [float("nan"), float("inf"), -float("inf")])
def test_a_non_finite_output_stops_the_run_before_any_input_receives_it(bad):
    received = []

    class Probe(Gain):
        def set_inputs(self, values):
            received.append(values["u"])
            super().set_inputs(values)

    sys = System([Signal("src", [1.0, 2.0, 3.0, bad, 5.0]), Probe("g")], [Connection("src.y", "g.u")])
    master = Master(sys, 0.1)
    master.initialize()
    with pytest.raises(ComponentError) as info:
        master.run(10)
    assert str(info.value) == (
        f"component 'src' at t = 0.3 s: output 'y' = {bad!r} is not finite (it feeds g.u); "
        "the run stops before the value spreads"
    )
    assert received == [1.0, 1.0, 2.0, 3.0]  # initialisation, t = 0, 0.1, 0.2: never the bad value
    assert master.recorder["src.y"].tolist() == [1.0, 2.0, 3.0]


def test_finite_outputs_whose_sum_overflows_pass():
    big = 1.7e308
    sys = System([Signal("a", [big] * 3), Signal("b", [big] * 3), Gain("g", 1.0)], [Connection("a.y", "g.u")])
    master = Master(sys, 0.1)
    master.initialize()
    master.run(2)
    assert master.recorder["g.y"].tolist() == [big, big]


def test_the_stop_point_is_recorded_once():
    sys = System([Signal("s", [0.0, 1.0, 2.0, 3.0, 4.0], stop_after=3)], [])
    master = Master(sys, 0.5)
    master.initialize()
    assert master.run(10) == 3
    master.finish()
    assert master.recorder["time_s"].tolist() == [0.0, 0.5, 1.0, 1.5]
    assert master.recorder["s.y"].tolist() == [0.0, 1.0, 2.0, 3.0]


class Latch(Component):
    """Two-phase initialisation: records the input it has when initialisation mode ends; y = u."""

    def __init__(self, name):
        super().__init__(name)
        self.description = ComponentDescription(
            "latch", (Port("u", "m"),), (Port("y", "m"), Port("u0", "m")), feedthrough=frozenset({("u", "y")})
        )
        self.u, self.u0, self.calls = 0.0, None, []

    def initialize(self, t0):
        raise AssertionError("the master uses enter/exit_initialization")

    def enter_initialization(self, t0):
        self.calls.append("enter")

    def exit_initialization(self):
        self.calls.append("exit")
        self.u0 = self.u

    def set_inputs(self, values):
        self.calls.append("set")
        self.u = values["u"]

    def get_outputs(self):
        return {"y": self.u, "u0": self.u0 if self.u0 is not None else float(-1)}

    def do_step(self, t, h):
        pass


def test_connected_inputs_at_t0_are_set_in_initialisation_mode_in_order():
    a, b = Latch("a"), Latch("b")
    sys = System([b, a, Signal("src", [4.0, 5.0])], [Connection("src.y", "a.u"), Connection("a.y", "b.u")])
    master = Master(sys, 0.1)
    master.initialize()
    assert a.calls == ["enter", "set", "exit"] and b.calls == ["enter", "set", "exit"]
    assert a.u0 == 4.0 and b.u0 == 4.0  # b saw a's output at t0, computed from src in initialisation mode
    master.run(2)
    assert master.recorder["b.y"].tolist() == [4.0, 5.0]


def test_delayed_connections_carry_zero_in_initialisation_and_at_the_first_step():
    a = Latch("a")
    sys = System([a, Signal("src", [4.0, 5.0, 6.0])], [Connection("src.y", "a.u", delayed=True)])
    master = Master(sys, 0.1)
    master.initialize()
    assert a.u0 == 0.0
    master.run(3)
    assert master.recorder["a.y"].tolist() == [0.0, 4.0, 5.0]
