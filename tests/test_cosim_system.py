"""System validation (names, causality, units, required inputs, loops) and the master's semantics."""

import pytest

from wpl_mbd.components.protocol import Component, ComponentDescription, Port
from wpl_mbd.cosim import Connection, Master, System
from wpl_mbd.errors import ComponentError, ConnectionError_


class Gain(Component):
    """y = k u (direct feedthrough)."""

    def __init__(self, name, k=2.0, unit="m"):
        super().__init__(name)
        self.description = ComponentDescription("gain", (Port("u", unit),), (Port("y", unit),),
                                                feedthrough=frozenset({("u", "y")}))
        self.k, self.u = k, 0.0

    def initialize(self, t0): pass
    def set_inputs(self, values): self.u = values.get("u", self.u)
    def get_outputs(self): return {"y": self.k * self.u}
    def do_step(self, t, h): pass


class Integrator(Component):
    """x' = u, y = x (no feedthrough), forward Euler over a step; fails after ``fail_after_s``."""

    def __init__(self, name, x0=1.0, fail_after_s=None):
        super().__init__(name)
        self.description = ComponentDescription("int", (Port("u", "m"),), (Port("y", "m"),), feedthrough=frozenset())
        self.x, self.u, self.fail = x0, 0.0, fail_after_s

    def initialize(self, t0): pass
    def set_inputs(self, values): self.u = values.get("u", self.u)
    def get_outputs(self): return {"y": self.x}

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
    assert str(info.value) == ("sys.toml: algebraic loop: a.y -> b.y -> a.y; break it by marking one connection "
                               "in the loop `delayed = true` in the system file")


def test_a_delayed_connection_breaks_the_loop_with_the_previous_value():
    sys = System([Gain("a", 0.5), Gain("b", 1.0), Integrator("src", x0=1.0)],
                 [Connection("src.y", "a.u"), Connection("a.y", "b.u"), Connection("b.y", "src.u", delayed=True)])
    master = Master(sys, 1.0)
    master.initialize()
    master.run(3)
    # src.u at step n is b.y of step n-1 (0 before the first step): x = 1, 1 + 0, 1 + 0.5
    assert master.recorder["src.y"].tolist() == [1.0, 1.0, 1.5]


@pytest.mark.parametrize("conn,message", [
    (Connection("x.y", "g.u"), "connection x.y -> g.u: unknown component 'x'; components are ['g', 'i']"),
    (Connection("i.u", "g.u"), "connection i.u -> g.u: 'i.u' is an input of 'i'; a connection starts at an output: ['y']"),
    (Connection("i.y", "g.v"), "connection i.y -> g.v: 'g.v' is not a port of 'g'; a connection ends at an input: ['u']"),
])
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
        System([Gain("g"), Integrator("i"), Integrator("j")],
               [Connection("i.y", "g.u"), Connection("j.y", "g.u"), Connection("g.y", "i.u"), Connection("g.y", "j.u")])


def test_a_failing_component_is_named_and_the_record_is_kept():
    sys = System([Gain("g", -1.0), Integrator("i", fail_after_s=0.25)], [Connection("i.y", "g.u"), Connection("g.y", "i.u")])
    master = Master(sys, 0.1)
    master.initialize()
    with pytest.raises(ComponentError) as info:
        master.run(10)
    assert str(info.value) == "component 'i' at t = 0.3 s: RuntimeError: model blew up"
    assert len(master.recorder) == 4  # t = 0, 0.1, 0.2, 0.3 were recorded before the failure
