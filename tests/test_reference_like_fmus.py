"""Third-party-shaped FMUs (tests/reference_like_fmus.py, after the Modelica Reference FMUs Stair
and Feedthrough) through our master, checked against fmpy.simulate_fmu at the same sampling
and against closed forms: a run an FMU ends, start values of non-parameters, declared types
and ranges, every FMI type connected and recorded, inputs set in initialisation mode.

fmpy.simulate_fmu (0.3.x, co-simulation) sets the inputs of t_k, steps, then reads the outputs
at t_{k+1} before it sets the inputs of t_{k+1}; our master reads them after. So an output fed
through from a changing input reads fmpy[j] == ours[j - 1] (j >= 1); row 0 (read after
initialisation with u(t0)) and every output without feedthrough agree row for row.
"""

from __future__ import annotations

import csv

import numpy as np
import pytest
from conftest import build_test_fmu
from fmpy import simulate_fmu
from fmpy.validation import validate_fmu
from reference_like_fmus import FEEDTHROUGH_C, FEEDTHROUGH_XML, STAIR_C, STAIR_XML

from wpl_mbd.assembly import load_system
from wpl_mbd.components.fmu import FmuComponent
from wpl_mbd.components.protocol import Component, ComponentDescription, Port
from wpl_mbd.cosim import Connection, Master, System
from wpl_mbd.errors import ConfigError, ConnectionError_

H = 0.25  # binary-exact steps: our t0 + k h and fmpy's start + k * interval are the same floats


@pytest.fixture(scope="module")
def fmus(tmp_path_factory):
    d = tmp_path_factory.mktemp("reference_like")
    return {
        "dir": d,
        "stair": build_test_fmu(d, "stair", STAIR_C, STAIR_XML),
        "feedthrough": build_test_fmu(d, "feedthrough", FEEDTHROUGH_C, FEEDTHROUGH_XML),
    }


def stair_system(fmus, extra: str = "", record_every: int = 1):
    """stair -> feedthrough (counter into an Integer input), stop time 12 s."""
    path = fmus["dir"] / f"stair_{len(extra)}_{record_every}.toml"
    path.write_text(f"""
[system]
name = "stair"
description = "an FMU that ends the run"
step_s = {H}
stop_time_s = 12.0
record_every_steps = {record_every}

[components.stair]
kind = "fmu"
model = "stair.fmu"
{extra}

[components.ft]
kind = "fmu"
model = "feedthrough.fmu"

[[connections]]
from = "stair.counter"
to = "ft.int_in"
""")
    return path


def test_both_fmus_pass_fmpy_validation(fmus):
    assert validate_fmu(str(fmus["stair"])) == []
    assert validate_fmu(str(fmus["feedthrough"])) == []


def test_a_run_the_fmu_ends_is_recorded_once_per_point_like_fmpy(fmus):
    run = load_system(stair_system(fmus)).run()
    assert run.error is None
    t, counter = run.recorder["time_s"], run.recorder["stair.counter"]
    # the counter reaches 10 at t = 9 s: the FMU ends the run there; 0, 0.25, ..., 9 once each
    np.testing.assert_array_equal(t, np.arange(37) * H)
    np.testing.assert_array_equal(counter, 1 + np.floor(t))
    np.testing.assert_array_equal(run.recorder["ft.int_out"], counter)  # Integer -> Integer, fed through
    theirs = simulate_fmu(str(fmus["stair"]), stop_time=12.0, output_interval=H, output=["counter"])
    np.testing.assert_array_equal(theirs["time"], t)
    np.testing.assert_array_equal(theirs["counter"], counter)


def test_the_point_a_component_stops_at_is_recorded_also_between_recorded_points(fmus):
    run = load_system(stair_system(fmus, record_every=5)).run()
    # every 5th point (k = 0, 5, ..., 35), and the stop point k = 36 (t = 9 s), once
    np.testing.assert_array_equal(run.recorder["time_s"], [*(np.arange(0, 36, 5) * H), 9.0])
    np.testing.assert_array_equal(run.recorder["stair.counter"], [*(1 + np.floor(np.arange(0, 36, 5) * H)), 10])


def test_master_step_returns_false_at_the_stop_and_finish_adds_no_row(fmus):
    built = load_system(stair_system(fmus))
    master = Master(built.system, H)
    master.initialize(0.0)
    assert master.run(1000) == 36 and master.t == 9.0
    assert not master.step() and len(master.recorder) == 37  # asking again records nothing new
    master.finish()
    master.terminate()
    assert len(master.recorder) == 37 and master.recorder["time_s"][-1] == 9.0


def test_start_value_of_an_output_with_initial_exact(fmus):
    # like BouncingBall's h: an output with initial="exact", set by name from the system file
    run = load_system(stair_system(fmus, "start = { counter = 4 }")).run()
    t, counter = run.recorder["time_s"], run.recorder["stair.counter"]
    np.testing.assert_array_equal(t, np.arange(25) * H)  # 4 + floor(t) reaches 10 at t = 6 s
    np.testing.assert_array_equal(counter, 4 + np.floor(t))
    theirs = simulate_fmu(
        str(fmus["stair"]), stop_time=12.0, output_interval=H, output=["counter"], start_values={"counter": 4}
    )
    np.testing.assert_array_equal(theirs["time"], t)
    np.testing.assert_array_equal(theirs["counter"], counter)


@pytest.mark.parametrize(
    "table,key,value,message",
    [
        # parameters: the model registry checks names and declared ranges when the system is built
        ("parameters", "gain", 0.3, "must be a number in [0.5, 1] (the declared range of FMU 'feedthrough')"),
        ("parameters", "gain", 1.5, "must be a number in [0.5, 1] (the declared range of FMU 'feedthrough')"),
        ("parameters", "gain", "0.6", "must be a number in [0.5, 1] (the declared range of FMU 'feedthrough')"),
        ("parameters", "real_in", 1.0, "not a parameter of FMU 'feedthrough'; parameters: ['gain']"),
        # start values: the FMU component checks names, types and declared ranges
        ("start", "gain", 0.6, "a parameter of FMU 'feedthrough': give it under parameters"),
        (
            "start",
            "int_in",
            101,
            "outside the declared range of Integer input of FMU 'feedthrough': min = -100, max = 100",
        ),
        ("start", "int_in", 1.5, "an integer (Integer input of FMU 'feedthrough')"),
        ("start", "bool_in", 1, "true or false (Boolean input of FMU 'feedthrough')"),
        ("start", "string_in", 3, "a string (String input of FMU 'feedthrough')"),
        (
            "start",
            "enum_in",
            "Four",
            "one of the items 'One' (1), 'Two' (2), 'Three' (3) (Enumeration input of FMU "
            "'feedthrough', type 'Option')",
        ),
        (
            "start",
            "enum_in",
            4,
            "one of the items 'One' (1), 'Two' (2), 'Three' (3) (Enumeration input of FMU "
            "'feedthrough', type 'Option')",
        ),
        (
            "start",
            "real_out",
            1.0,
            "output of FMU 'feedthrough' with initial = 'calculated': FMI 2.0 lets a master set "
            "only inputs and variables with initial = 'exact' or 'approx'; those are: bool_in, "
            "enum_in, int_in, real_in, string_in",
        ),
        (
            "start",
            "nope",
            1.0,
            "not a variable of FMU 'feedthrough'; variables that take a start value: bool_in, enum_in, "
            "int_in, real_in, string_in",
        ),
    ],
)
def test_values_are_checked_against_the_declared_type_and_range(fmus, table, key, value, message):
    toml_value = str(value).lower() if isinstance(value, bool) else f'"{value}"' if isinstance(value, str) else value
    path = fmus["dir"] / "bad.toml"
    path.write_text(f"""
[system]
name = "bad"
description = "one bad value"
step_s = 0.25
stop_time_s = 1.0

[components.ft]
kind = "fmu"
model = "feedthrough.fmu"
{table} = {{ {key} = {toml_value} }}

[[connections]]
from = "ft.real_out"
to = "ft.real_in"
delayed = true
""")
    with pytest.raises(ConfigError) as err:
        load_system(path)
    assert str(err.value) == f"{path}: components.ft.{table}.{key} = {value!r}: {message}"


def test_the_fmu_component_checks_parameters_too(fmus):
    path = fmus["feedthrough"]
    for value, message in (
        (True, "a number (Real parameter of FMU 'feedthrough')"),
        (float("nan"), "a finite number (Real parameter of FMU 'feedthrough')"),
    ):
        with pytest.raises(ConfigError) as err:
            FmuComponent("ft", path, {"gain": value})
        assert str(err.value) == f"{path}: gain = {value!r}: {message}"
    with pytest.raises(ConfigError) as err:
        FmuComponent("ft", path, {"real_in": 1.0})
    assert str(err.value) == (
        f"{path}: real_in = 1.0: input of FMU 'feedthrough', not a parameter (give its value "
        "under start); parameters: gain"
    )


def test_accepted_values_keep_their_types(fmus):
    c = FmuComponent(
        "ft",
        fmus["feedthrough"],
        {"gain": 1},
        start={"enum_in": "Two", "int_in": -100, "bool_in": True, "string_in": "naïve", "real_in": 2},
    )
    assert c.parameters == {"gain": 1.0} and type(c.parameters["gain"]) is float
    assert c.start_values == {"enum_in": 2, "int_in": -100, "bool_in": True, "string_in": "naïve", "real_in": 2.0}
    c.initialize(0.0)
    assert c.get_outputs() == {
        "real_out": 2.0,
        "real_in_at_init": 2.0,
        "int_out": -100,
        "enum_out": 2,
        "bool_out": True,
        "string_out": "naïve",
    }
    c.terminate()


# ----------------------------------------------------------------------------- every type, connected


def real(k):
    return 0.5 * k - 3.0


def count(k):
    return k % 7 - 3


def flag(k):
    return k % 3 == 0


def option(k):
    return 1 + k % 3


class Source(Component):
    """Outputs of every numeric FMI type, a closed form of the step index k."""

    def __init__(self, name="src"):
        super().__init__(name)
        self.description = ComponentDescription(
            "source",
            (),
            (
                Port("real", "1"),
                Port("count", "1", type="Integer"),
                Port("flag", "1", type="Boolean"),
                Port("option", "1", type="Enumeration", declared_type="Option"),
            ),
            feedthrough=frozenset(),
        )
        self.k = 0

    def initialize(self, t0):
        self.k = 0

    def set_inputs(self, values):
        pass

    def get_outputs(self):
        k = self.k
        return {"real": real(k), "count": count(k), "flag": flag(k), "option": option(k)}

    def do_step(self, t, h):
        self.k += 1


PAIRS = [("real", "real_in"), ("count", "int_in"), ("flag", "bool_in"), ("option", "enum_in")]
OUTS = {"real_in": "real_out", "int_in": "int_out", "bool_in": "bool_out", "enum_in": "enum_out"}


def test_every_type_connects_records_and_matches_fmpy(fmus, tmp_path):
    n = 24
    a = FmuComponent("a", fmus["feedthrough"], start={"string_in": "hello, wörld"})
    b = FmuComponent("b", fmus["feedthrough"], {"gain": 0.5})
    conns = [Connection(f"src.{s}", f"a.{d}") for s, d in PAIRS]
    conns += [Connection(f"a.{o}", f"b.{i}") for i, o in [*OUTS.items(), ("string_in", "string_out")]]
    system = System([b, a, Source()], conns)
    assert system.order == ["src", "a", "b"]
    master = Master(system, H)
    master.initialize(0.0)
    master.run(n)
    master.finish()
    master.terminate()
    ours = master.recorder
    k = np.arange(n + 1)
    np.testing.assert_array_equal(ours["time_s"], k * H)
    np.testing.assert_array_equal(ours["a.real_out"], 0.75 * real(k))
    np.testing.assert_array_equal(ours["a.int_out"], count(k))
    np.testing.assert_array_equal(ours["a.bool_out"], flag(k))
    np.testing.assert_array_equal(ours["a.enum_out"], option(k))
    np.testing.assert_array_equal(ours["b.real_out"], 0.5 * 0.75 * real(k))
    for o in OUTS.values():
        if o != "real_out":
            np.testing.assert_array_equal(ours[f"b.{o}"], ours[f"a.{o}"])
    # inputs at t0 were set in initialisation mode, in order: a saw src.real(0), b saw a.real_out(0)
    np.testing.assert_array_equal(ours["a.real_in_at_init"], np.full(n + 1, real(0)))
    np.testing.assert_array_equal(ours["b.real_in_at_init"], np.full(n + 1, 0.75 * real(0)))
    # String ports: connected and recorded beside the numeric columns
    text = master.text_recorder
    assert text.columns == ["time_s", "a.string_out", "b.string_out"] and len(text) == n + 1
    assert text["a.string_out"] == text["b.string_out"] == ["hello, wörld"] * (n + 1)
    with open(text.write_csv(tmp_path / "strings.csv"), newline="", encoding="utf-8") as f:
        rows = list(csv.reader(f))
    assert rows[0] == text.columns and rows[1] == ["0", "hello, wörld", "hello, wörld"] and rows[-1][0] == "6"

    signals = np.array(
        [(kk * H, real(kk), count(kk), flag(kk), option(kk)) for kk in k],
        dtype=[("time", float), ("real_in", float), ("int_in", np.int32), ("bool_in", np.bool_), ("enum_in", np.int32)],
    )
    theirs = simulate_fmu(
        str(fmus["feedthrough"]),
        stop_time=n * H,
        output_interval=H,
        input=signals,
        start_values={"string_in": "hello, wörld"},
        output=[*OUTS.values(), "real_in_at_init"],
    )
    np.testing.assert_array_equal(theirs["time"], ours["time_s"])
    np.testing.assert_array_equal(theirs["real_in_at_init"], ours["a.real_in_at_init"])
    for o in OUTS.values():  # read after initialisation: equal; then fmpy reads before it sets the new inputs
        assert theirs[o][0] == ours[f"a.{o}"][0], o
        np.testing.assert_array_equal(np.asarray(theirs[o][1:], float), ours[f"a.{o}"][:-1], err_msg=o)


def test_real_to_integer_needs_a_declared_conversion(fmus):
    a = FmuComponent("a", fmus["feedthrough"])
    with pytest.raises(ConnectionError_) as err:
        System([Source(), a], [Connection("src.real", "a.int_in")])
    assert str(err.value) == (
        "connection src.real -> a.int_in: type mismatch: 'src.real' is Real, 'a.int_in' is "
        "Integer; a Real value would be truncated; declare how to convert it on the connection: "
        'conversion = "round" (or "floor", "ceil", "truncate")'
    )
    with pytest.raises(
        ConnectionError_,
        match=r"'src.real' is Real, 'a.bool_in' is Boolean; declare conversion = "
        r"\"nonzero\"",
    ):
        System([Source(), a], [Connection("src.real", "a.bool_in")])
    with pytest.raises(
        ConnectionError_,
        match=r"conversion = 'round' converts Real to Integer; 'src.count' is "
        r"Integer, 'a.int_in' is Integer",
    ):
        System([Source(), a], [Connection("src.count", "a.int_in", conversion="round")])
    with pytest.raises(
        ConnectionError_,
        match=r"type mismatch: 'a.string_out' is String, 'a.real_in' is Real; "
        r"no conversion from String to Real",
    ):
        System([a], [Connection("a.string_out", "a.real_in", delayed=True)])
    # Integer -> Real needs none; Real -> Integer with round: nearest, halves away from zero
    system = System(
        [Source(), a], [Connection("src.count", "a.real_in"), Connection("src.real", "a.int_in", conversion="round")]
    )
    master = Master(system, H)
    master.initialize(0.0)
    master.run(8)
    master.terminate()
    # src.real = -3, -2.5, -2, -1.5, -1, -0.5, 0, 0.5
    assert master.recorder["a.int_out"].tolist() == [-3, -3, -2, -2, -1, -1, 0, 1]
    assert master.recorder["a.real_out"].tolist() == [0.75 * count(k) for k in range(8)]


def test_enumerations_of_different_types_do_not_connect(fmus):
    class Other(Source):
        def __init__(self):
            super().__init__("other")
            self.description = ComponentDescription(
                "other", (), (Port("option", "1", type="Enumeration", declared_type="Colour"),), feedthrough=frozenset()
            )

    with pytest.raises(
        ConnectionError_,
        match=r"enumeration mismatch: 'other.option' is of type 'Colour', "
        r"'a.enum_in' of type 'Option'",
    ):
        System([Other(), FmuComponent("a", fmus["feedthrough"])], [Connection("other.option", "a.enum_in")])


def test_integer_input_refuses_a_fraction_set_directly(fmus):
    from wpl_mbd.errors import ComponentError

    a = FmuComponent("a", fmus["feedthrough"])
    a.initialize(0.0)
    with pytest.raises(ComponentError, match=r"set_inputs: Integer input 'int_in' got 1.48, needs an integral value"):
        a.set_inputs({"int_in": 1.48})
    with pytest.raises(
        ComponentError,
        match=r"set_inputs: Enumeration input 'enum_in' got 7, needs one of the item "
        r"values 1 \(One\), 2 \(Two\), 3 \(Three\)",
    ):
        a.set_inputs({"enum_in": 7})
    a.set_inputs({"int_in": 5.0, "bool_in": 1, "string_in": "x"})
    assert a.get_outputs()["int_out"] == 5 and a.get_outputs()["string_out"] == "x"
    a.terminate()


def test_start_values_are_for_fmu_components(tmp_path):
    path = tmp_path / "py.toml"
    path.write_text(
        """
[system]
name = "py"
description = "a python model with start values"
step_s = 0.01
scenario = "x.toml"
method = "adam"

[components.human]
kind = "python"
model = "spring_human"
start = { pos_x_m = 1.0 }

connections = []
""".replace("connections = []\n", "").replace("[system]", "connections = []\n\n[system]")
    )
    with pytest.raises(
        ConfigError,
        match=r"components.human.start.*start values are for FMU components "
        r"\(kind = 'fmu'\); use parameters",
    ):
        load_system(path)


def test_simulate_writes_string_signals_into_the_run_folder(fmus, tmp_path):
    from wpl_mbd.cli import main

    path = fmus["dir"] / "strings.toml"
    path.write_text(
        f"""
[system]
name = "strings"
description = "a String start value fed through to a String output"
step_s = {H}
stop_time_s = 1.0

[components.ft]
kind = "fmu"
model = "feedthrough.fmu"
start = {{ string_in = "hello, wörld" }}
""".replace("[system]", "connections = []\n\n[system]")
    )
    out = tmp_path / "run"
    assert main(["simulate", str(path), "--out", str(out), "--no-progress"]) == 0
    with open(out / "timeseries-text.csv", newline="", encoding="utf-8") as f:
        rows = list(csv.reader(f))
    # 1 s at 0.25 s: the points 0, 0.25, ..., 1.0, each once, the string as it was set
    assert rows == [["time_s", "ft.string_out"]] + [[f"{k * H:.12g}", "hello, wörld"] for k in range(5)]
