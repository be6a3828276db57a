"""SSP 1.0 export: the SSD validates, runs in fmpy.ssp.simulate_ssp and gives our master's signals.

The index relation (wpl_mbd/cosim/ssp.py): fmpy's row j holds the values at t_{j+1}, ours row
j + 1; an output fed through from a connected input reads g(x_{j+1}, u_j) in fmpy.
"""

from __future__ import annotations

import shutil
import zipfile
from pathlib import Path

import numpy as np
import pytest
from conftest import build_test_fmu
from fmpy.ssp.simulation import simulate_ssp
from fmpy.ssp.ssd import read_ssd
from lxml import etree

from wpl_mbd.assembly import load_system
from wpl_mbd.cosim.ssp import (
    export_ssp,
    feedthrough_outputs,
    index_relation_holds,
    ssp_experiment,
    ssp_parameter_set,
    validate_ssp,
)
from wpl_mbd.errors import ConfigError, WplError

ROOT = Path(__file__).resolve().parents[1]
HUMAN_SENSOR = ROOT / "models" / "systems" / "human-sensor-fmu.toml"


def run_fmpy(path):
    return simulate_ssp(str(path), parameter_set=ssp_parameter_set(path), **ssp_experiment(path))


def sources(built):
    return {c.dst: c.src for c in built.system.connections}


def assert_shifted(built, ours, theirs, exact: bool, skip=()):
    """fmpy row j == our row j + 1 for every output and connected input (its source's column)."""
    n = min(len(theirs), len(ours) - 1)
    assert n > 10
    columns = [(c, c) for c in ours.columns[1:]] + list(sources(built).items())
    for fmpy_col, our_col in columns:
        if fmpy_col in skip:
            continue
        got, want = np.asarray(theirs[fmpy_col][:n], float), ours[our_col][1 : n + 1]
        if exact:
            np.testing.assert_array_equal(got, want, err_msg=fmpy_col)
        else:  # fmpy accumulates its time (tau += h): the FMUs see times ~1e-12 s apart
            scale = max(1.0, float(np.abs(want).max()))
            assert np.abs(got - want).max() <= 1e-12 * scale, fmpy_col
    np.testing.assert_allclose(theirs["time"][:n], ours["time_s"][:n], rtol=0, atol=1e-9)
    return n


# ----------------------------------------------------------------------------- our FMUs


@pytest.fixture(scope="module")
def human_sensor(tmp_path_factory):
    built = load_system(HUMAN_SENSOR)
    path = export_ssp(built, tmp_path_factory.mktemp("ssp") / "human-sensor.ssp")
    return built, path


def test_human_sensor_ssd_content(human_sensor):
    built, path = human_sensor
    validate_ssp(path)
    with zipfile.ZipFile(path) as zf:
        assert sorted(zf.namelist()) == ["SystemStructure.ssd", "resources/human.fmu", "resources/sensor.fmu"]
        for name in ("human", "sensor"):  # the FMUs our master ran, unchanged
            assert zf.read(f"resources/{name}.fmu") == built.system.components[name].info.path.read_bytes()
    ssd = read_ssd(str(path), validate=True)
    # OMSimulator's identifiers are [a-zA-Z][a-zA-Z0-9_]*: the name is made one, the original kept
    assert ssd.version == "1.0" and ssd.name == ssd.system.name == "human_sensor_fmu"
    root = etree.fromstring(zipfile.ZipFile(path).read("SystemStructure.ssd"))
    assert root.get("description") == built.spec.system.description + " [wpl-mbd name: 'human-sensor-fmu']"
    elements = {e.name: e for e in ssd.system.elements}
    assert sorted(elements) == ["human", "sensor"]
    assert elements["human"].source == "resources/human.fmu"
    kinds = {(e, c.name): c.kind for e, el in elements.items() for c in el.connectors}
    assert kinds[("human", "force_y_N")] == "output" and kinds[("sensor", "force_y_N")] == "input"
    assert kinds[("human", "seed")] == "parameter" and kinds[("sensor", "noise_sigma_N")] == "parameter"
    assert ("human", "learning") not in kinds and ("human", "pos_x_m") not in kinds  # unconnected inputs
    got = {(c.startElement, c.startConnector, c.endElement, c.endConnector) for c in ssd.system.connections}
    assert got == {("human", f"force_{a}_N", "sensor", f"force_{a}_N") for a in "xyz"}
    for name, cfg in built.spec.components.items():
        (binding,) = elements[name].parameterBindings
        (pset,) = binding.parameterValues
        assert {p.name: float(p.value) for p in pset.parameters} == {k: float(v) for k, v in cfg.parameters.items()}
    assert {u.name for u in ssd.units} >= {"N", "N/m", "s", "Hz", "1"}
    ssd_text = zipfile.ZipFile(path).read("SystemStructure.ssd").decode()
    assert '<ssc:Real unit="N"/>' in ssd_text and "<ssc:Integer/>" in ssd_text
    assert ssp_experiment(path) == {"start_time": 0.0, "stop_time": 10.0, "step_size": 0.001}
    ps = ssp_parameter_set(path)
    values = {p.name: p.value for p in ps.parameters}
    assert values["human.seed"] == 7 and type(values["human.seed"]) is int
    assert values["sensor.noise_sigma_N"] == 0.2


def test_human_sensor_export_is_deterministic(human_sensor, tmp_path):
    built, path = human_sensor
    assert export_ssp(built, tmp_path / "again.ssp").read_bytes() == path.read_bytes()


def test_human_sensor_in_fmpy_equals_our_master_shifted_by_one_row(human_sensor):
    built, path = human_sensor
    assert index_relation_holds(built) and feedthrough_outputs(built) == []
    ours = built.run()
    assert ours.error is None and len(ours.recorder) == 10001  # t = 0 .. 10 s
    theirs = run_fmpy(path)
    n = assert_shifted(built, ours.recorder, theirs, exact=False)
    assert n == min(len(theirs), len(ours.recorder) - 1) >= 9999  # every row both have is checked
    assert np.abs(ours.recorder["sensor.measured_force_y_N"]).max() > 100  # not a trivial run
    # simulate_ssp applies only its parameter_set argument, not the SSD's ParameterBindings
    bare = simulate_ssp(str(path), **ssp_experiment(path))
    assert np.abs(bare["human.force_y_N"][:n] - ours.recorder["human.force_y_N"][1 : n + 1]).max() > 1.0


def test_binary_exact_step_gives_bit_identical_signals(tmp_path):
    text = HUMAN_SENSOR.read_text().replace("step_s = 0.001", "step_s = 0.0009765625")
    text = text.replace("stop_time_s = 10.0", "stop_time_s = 3.0")
    (tmp_path / "hs.toml").write_text(text)
    built = load_system(tmp_path / "hs.toml")
    path = export_ssp(built, tmp_path / "hs.ssp")
    assert_shifted(built, built.run().recorder, run_fmpy(path), exact=True)


def test_non_fmu_system_is_rejected(tmp_path):
    path = ROOT / "models" / "systems" / "paper-sim-python.toml"
    with pytest.raises(ConfigError) as err:
        export_ssp(load_system(path), tmp_path / "x.ssp")
    assert str(err.value) == f"{path}: components.controller.kind = 'python': SSP export needs an FMU-only system"
    assert not (tmp_path / "x.ssp").exists()


# ----------------------------------------------------------------------------- a third-party-style FMU

TPL_LAG_C = r"""
/* tpl_lag: y' = (drive - y) / T with drive = (negate ? -k : k) u + r + bias, exact for held inputs.
   Outputs: y, s = y + u (feeds through from u), steps + offset, echo (count_in latched in doStep),
   high = y > thr. Written for test_ssp.py against the FMI 2.0 headers only. */
#include <math.h>
#include <stdlib.h>
#include <string.h>
#include "fmi2FunctionTypes.h"
#define API __attribute__((visibility("default")))
#define NOT_SUPPORTED(f) API fmi2Status f() { return fmi2Error; }

enum { U, R, Y, S, TAU, K, BIAS, Y0, THR, NREAL };
enum { STEPS, COUNT_IN, ECHO, OFFSET, NINT };
enum { HOLD, HIGH, NEGATE, NBOOL };

typedef struct { double r[NREAL]; int i[NINT]; int b[NBOOL]; int count; double time; } Lag;

static void set_defaults(Lag *m) {
    memset(m, 0, sizeof *m);
    m->r[U] = 0.25; m->r[TAU] = 1.0; m->r[K] = 1.0; m->r[THR] = 0.5;
}
static void outputs(Lag *m) {
    m->r[S] = m->r[Y] + m->r[U];
    m->i[STEPS] = m->count + m->i[OFFSET];
    m->b[HIGH] = m->r[Y] > m->r[THR];
}

API const char *fmi2GetTypesPlatform(void) { return "default"; }
API const char *fmi2GetVersion(void) { return "2.0"; }
API fmi2Status fmi2SetDebugLogging() { return fmi2OK; }
API fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid, fmi2String res,
                                  const fmi2CallbackFunctions *cb, fmi2Boolean visible, fmi2Boolean log) {
    Lag *m;
    if (type != fmi2CoSimulation || strcmp(guid, "{7d1c0a52-tpl-lag}") != 0) return NULL;
    m = malloc(sizeof(Lag));
    if (m) set_defaults(m);
    return m;
}
API void fmi2FreeInstance(fmi2Component c) { free(c); }
API fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean td, fmi2Real tol, fmi2Real t0, fmi2Boolean sd,
                                   fmi2Real stop) { ((Lag *)c)->time = t0; return fmi2OK; }
API fmi2Status fmi2EnterInitializationMode(fmi2Component c) { return fmi2OK; }
API fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    Lag *m = (Lag *)c;
    if (!(m->r[TAU] > 0)) return fmi2Error;
    m->r[Y] = m->r[Y0];
    m->i[ECHO] = m->i[COUNT_IN];
    return fmi2OK;
}
API fmi2Status fmi2Terminate(fmi2Component c) { return fmi2OK; }
API fmi2Status fmi2Reset(fmi2Component c) { set_defaults((Lag *)c); return fmi2OK; }
API fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean noSet) {
    Lag *m = (Lag *)c;
    double drive = (m->b[NEGATE] ? -m->r[K] : m->r[K]) * m->r[U] + m->r[R] + m->r[BIAS];
    if (!m->b[HOLD]) m->r[Y] = drive + (m->r[Y] - drive) * exp(-h / m->r[TAU]);
    m->count++;
    m->i[ECHO] = m->i[COUNT_IN];
    m->time = t + h;
    return fmi2OK;
}
#define GETSET(T, arr, n, conv)                                                                        \
API fmi2Status fmi2Get##T(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2##T v[]) {   \
    Lag *m = (Lag *)c; size_t k;                                                                       \
    outputs(m);                                                                                        \
    for (k = 0; k < nvr; k++) {                                                                        \
        if (vr[k] >= n) return fmi2Error;                                                              \
        v[k] = m->arr[vr[k]];                                                                          \
    }                                                                                                  \
    return fmi2OK;                                                                                     \
}                                                                                                      \
API fmi2Status fmi2Set##T(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2##T v[]) { \
    Lag *m = (Lag *)c; size_t k;                                                                       \
    for (k = 0; k < nvr; k++) {                                                                        \
        if (vr[k] >= n) return fmi2Error;                                                              \
        m->arr[vr[k]] = conv(v[k]);                                                                    \
    }                                                                                                  \
    return fmi2OK;                                                                                     \
}
#define ASIS(x) (x)
#define TRUTH(x) ((x) ? 1 : 0)
GETSET(Real, r, NREAL, ASIS)
GETSET(Integer, i, NINT, ASIS)
GETSET(Boolean, b, NBOOL, TRUTH)
API fmi2Status fmi2GetBooleanStatus(fmi2Component c, fmi2StatusKind s, fmi2Boolean *v) {
    *v = fmi2False;
    return s == fmi2Terminated ? fmi2OK : fmi2Discard;
}
API fmi2Status fmi2GetRealStatus(fmi2Component c, fmi2StatusKind s, fmi2Real *v) {
    *v = ((Lag *)c)->time;
    return s == fmi2LastSuccessfulTime ? fmi2OK : fmi2Discard;
}
NOT_SUPPORTED(fmi2GetString) NOT_SUPPORTED(fmi2SetString) NOT_SUPPORTED(fmi2GetFMUstate)
NOT_SUPPORTED(fmi2SetFMUstate) NOT_SUPPORTED(fmi2FreeFMUstate) NOT_SUPPORTED(fmi2SerializedFMUstateSize)
NOT_SUPPORTED(fmi2SerializeFMUstate) NOT_SUPPORTED(fmi2DeSerializeFMUstate)
NOT_SUPPORTED(fmi2GetDirectionalDerivative) NOT_SUPPORTED(fmi2SetRealInputDerivatives)
NOT_SUPPORTED(fmi2GetRealOutputDerivatives) NOT_SUPPORTED(fmi2CancelStep) NOT_SUPPORTED(fmi2GetStatus)
NOT_SUPPORTED(fmi2GetIntegerStatus) NOT_SUPPORTED(fmi2GetStringStatus)
"""

TPL_LAG_XML = """<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="tpl_lag" guid="{7d1c0a52-tpl-lag}"
  description="first-order lag with Integer and Boolean ports" variableNamingConvention="flat"
  generationTool="test_ssp.py">
  <CoSimulation modelIdentifier="tpl_lag" canHandleVariableCommunicationStepSize="true"/>
  <UnitDefinitions>
    <Unit name="V"><BaseUnit kg="1" m="2" s="-3" A="-1"/></Unit>
    <Unit name="s"><BaseUnit s="1"/></Unit>
  </UnitDefinitions>
  <ModelVariables>
    <ScalarVariable name="u" valueReference="0" causality="input" variability="continuous"><Real unit="V" start="0.25"/></ScalarVariable>
    <ScalarVariable name="r" valueReference="1" causality="input" variability="continuous"><Real unit="V" start="0"/></ScalarVariable>
    <ScalarVariable name="y" valueReference="2" causality="output" variability="continuous" initial="calculated"><Real unit="V"/></ScalarVariable>
    <ScalarVariable name="s" valueReference="3" causality="output" variability="continuous" initial="calculated"><Real unit="V"/></ScalarVariable>
    <ScalarVariable name="T" valueReference="4" causality="parameter" variability="fixed" initial="exact"><Real unit="s" start="1"/></ScalarVariable>
    <ScalarVariable name="k" valueReference="5" causality="parameter" variability="fixed" initial="exact"><Real start="1"/></ScalarVariable>
    <ScalarVariable name="bias" valueReference="6" causality="parameter" variability="fixed" initial="exact"><Real unit="V" start="0"/></ScalarVariable>
    <ScalarVariable name="y0" valueReference="7" causality="parameter" variability="fixed" initial="exact"><Real unit="V" start="0"/></ScalarVariable>
    <ScalarVariable name="thr" valueReference="8" causality="parameter" variability="fixed" initial="exact"><Real unit="V" start="0.5"/></ScalarVariable>
    <ScalarVariable name="steps" valueReference="0" causality="output" variability="discrete" initial="calculated"><Integer/></ScalarVariable>
    <ScalarVariable name="count_in" valueReference="1" causality="input" variability="discrete"><Integer start="0"/></ScalarVariable>
    <ScalarVariable name="echo" valueReference="2" causality="output" variability="discrete" initial="calculated"><Integer/></ScalarVariable>
    <ScalarVariable name="offset" valueReference="3" causality="parameter" variability="fixed" initial="exact"><Integer start="0"/></ScalarVariable>
    <ScalarVariable name="hold" valueReference="0" causality="input" variability="discrete"><Boolean start="false"/></ScalarVariable>
    <ScalarVariable name="high" valueReference="1" causality="output" variability="discrete" initial="calculated"><Boolean/></ScalarVariable>
    <ScalarVariable name="negate" valueReference="2" causality="parameter" variability="fixed" initial="exact"><Boolean start="false"/></ScalarVariable>
  </ModelVariables>
  <ModelStructure>
    <Outputs>
      <Unknown index="3" dependencies=""/>
      <Unknown index="4" dependencies="1"/>
      <Unknown index="10" dependencies=""/>
      <Unknown index="12" dependencies=""/>
      <Unknown index="15" dependencies=""/>
    </Outputs>
    <InitialUnknowns>
      <Unknown index="3"/><Unknown index="4"/><Unknown index="10"/><Unknown index="12"/><Unknown index="15"/>
    </InitialUnknowns>
  </ModelStructure>
</fmiModelDescription>
"""

# a and b in a loop through r (no feedthrough), c after b; b.s and c.s feed through from u.
# a.u is unconnected and keeps its start value 0.25 in both masters (it is not listed in the SSD).
LAGS_TOML = """
[system]
name = "three-lags"
description = "third-party-style lags: a loop a <-> b without feedthrough, c driven by b"
step_s = 0.0078125
stop_time_s = 2.0

[components.a]
kind = "fmu"
model = "tpl_lag.fmu"
parameters = { T = 0.2, bias = 1.0, thr = 0.4 }

[components.b]
kind = "fmu"
model = "tpl_lag.fmu"
parameters = { T = 0.5, k = 2.0, offset = 3 }

[components.c]
kind = "fmu"
model = "tpl_lag.fmu"
parameters = { T = 0.1, y0 = 0.3, negate = true }

[[connections]]
from = "a.y"
to = "b.u"

[[connections]]
from = "b.y"
to = "a.r"

[[connections]]
from = "a.high"
to = "b.hold"

[[connections]]
from = "a.steps"
to = "b.count_in"

[[connections]]
from = "b.y"
to = "c.u"
"""


@pytest.fixture(scope="module")
def lags(tmp_path_factory):
    d = tmp_path_factory.mktemp("tpl_lag")
    build_test_fmu(d, "tpl_lag", TPL_LAG_C, TPL_LAG_XML)
    (d / "lags.toml").write_text(LAGS_TOML)
    built = load_system(d / "lags.toml")
    return built, export_ssp(built, d / "lags.ssp")


def test_third_party_fmu_ssd_types_units_and_parameters(lags):
    built, path = lags
    ssd = read_ssd(str(path), validate=True)
    elements = {e.name: e for e in ssd.system.elements}
    kinds = {c.name: c.kind for c in elements["b"].connectors}
    assert kinds == {
        "u": "input",
        "hold": "input",
        "count_in": "input",
        "y": "output",
        "s": "output",
        "steps": "output",
        "echo": "output",
        "high": "output",
        "T": "parameter",
        "k": "parameter",
        "bias": "parameter",
        "y0": "parameter",
        "thr": "parameter",
        "offset": "parameter",
        "negate": "parameter",
    }
    text = zipfile.ZipFile(path).read("SystemStructure.ssd").decode()
    for fragment in (
        '<ssd:Connector name="y" kind="output">\n            <ssc:Real unit="V"/>',
        '<ssd:Connector name="k" kind="parameter">\n            <ssc:Real/>',
        '<ssd:Connector name="steps" kind="output">\n            <ssc:Integer/>',
        '<ssd:Connector name="hold" kind="input">\n            <ssc:Boolean/>',
        '<ssv:Boolean value="true"/>',
        '<ssv:Integer value="3"/>',
        '<ssv:Real value="0.3" unit="V"/>',
        '<ssc:Unit name="V">\n      <ssc:BaseUnit kg="1" m="2" s="-3" A="-1"/>',
    ):
        assert fragment in text, fragment
    values = {p.name: p.value for p in ssp_parameter_set(path).parameters}
    assert values == {
        "a.T": 0.2,
        "a.bias": 1.0,
        "a.thr": 0.4,
        "b.T": 0.5,
        "b.k": 2.0,
        "b.offset": 3,
        "c.T": 0.1,
        "c.y0": 0.3,
        "c.negate": True,
    }
    assert type(values["c.negate"]) is bool and type(values["b.offset"]) is int


def test_third_party_fmu_in_fmpy_equals_our_master_with_the_documented_shift(lags):
    built, path = lags
    assert index_relation_holds(built) and feedthrough_outputs(built) == ["b.s", "c.s"]
    ours = built.run().recorder
    theirs = run_fmpy(path)
    n = assert_shifted(built, ours, theirs, exact=True, skip=("b.s", "c.s"))
    assert n == 256
    # the run exercises every port kind: b holds while a is high, echoes a's step count (+ offset 3)
    assert ours["a.high"].any() and not ours["a.high"].all()
    assert ours["b.echo"][-1] == ours["a.steps"][-2] and ours["b.steps"][-1] == ours["a.steps"][-1] + 3
    assert ours["c.y"][0] == 0.3 and ours["c.y"][-1] < 0  # y0 and negate applied
    # outputs fed through from a connected input: fmpy reads them with the inputs of the step before
    for comp, src in (("b", "a.y"), ("c", "b.y")):
        got = np.asarray(theirs[f"{comp}.s"][:n], float)
        np.testing.assert_array_equal(got, ours[f"{comp}.y"][1 : n + 1] + ours[src][:n])
        assert np.abs(got - ours[f"{comp}.s"][1 : n + 1]).max() > 1e-3


def test_all_inputs_lists_unconnected_inputs_which_fmpy_cannot_run(lags, tmp_path):
    built, _ = lags
    path = export_ssp(built, tmp_path / "all.ssp", all_inputs=True)
    ssd = read_ssd(str(path), validate=True)
    a = next(e for e in ssd.system.elements if e.name == "a")
    assert {c.name for c in a.connectors if c.kind == "input"} == {"u", "r", "count_in", "hold"}
    # fmpy 0.3.32's get_connections assumes every listed input is connected (why the default omits them)
    with pytest.raises(UnboundLocalError):
        run_fmpy(path)


def test_delayed_connection_is_kept_as_an_annotation(lags, tmp_path):
    built, _ = lags
    shutil.copy(Path(built.system.components["a"].info.path), tmp_path / "tpl_lag.fmu")
    text = LAGS_TOML.replace('from = "b.y"\nto = "a.r"', 'from = "b.y"\nto = "a.r"\ndelayed = true')
    (tmp_path / "d.toml").write_text(text)
    delayed = load_system(tmp_path / "d.toml")
    assert not index_relation_holds(delayed)
    path = export_ssp(delayed, tmp_path / "d.ssp")
    text = zipfile.ZipFile(path).read("SystemStructure.ssd").decode()
    assert (
        '<ssd:Connection startElement="b" startConnector="y" endElement="a" endConnector="r">\n'
        '        <ssd:Annotations>\n          <ssc:Annotation type="org.wpl-mbd.cosim">\n'
        '            <wpl:Connection delayed="true"/>'
    ) in text


def test_fmpy_prefix_matching_is_caught(lags, tmp_path):
    built, _ = lags
    d = tmp_path / "p"
    d.mkdir()
    shutil.copy(Path(built.system.components["a"].info.path), d / "tpl_lag.fmu")
    (d / "s.toml").write_text(LAGS_TOML.replace("[components.c]", "[components.ab]").replace('"c.u"', '"ab.u"'))
    path = export_ssp(load_system(d / "s.toml"), d / "s.ssp")
    with pytest.raises(WplError, match="parameter 'ab.T' would be applied to component 'a'"):
        ssp_parameter_set(path)


# ----------------------------------------------------------------------------- OMSimulator's needs, every type

from reference_like_fmus import FEEDTHROUGH_C, FEEDTHROUGH_XML, STAIR_C, STAIR_XML  # noqa: E402

OMS_IDENT = r"[a-zA-Z][a-zA-Z0-9_]*"  # OMSimulator's identifier rule (its Identifier.cpp)
EVERY_TYPE_TOML = """
[system]
name = "every-type"
description = "an Integer source, a feedthrough FMU of every type, another fed by it"
step_s = 0.25
stop_time_s = 5.0

[components.stair-1]
kind = "fmu"
model = "stair.fmu"
start = { counter = 4 }

[components.ft-a]
kind = "fmu"
model = "feedthrough.fmu"
parameters = { gain = 0.5 }
start = { string_in = "hello", enum_in = "Two", bool_in = true }

[components.ft_a]
kind = "fmu"
model = "feedthrough.fmu"

[[connections]]
from = "stair-1.counter"
to = "ft-a.int_in"

[[connections]]
from = "ft-a.string_out"
to = "ft_a.string_in"

[[connections]]
from = "ft-a.enum_out"
to = "ft_a.enum_in"

[[connections]]
from = "ft-a.bool_out"
to = "ft_a.bool_in"

[[connections]]
from = "ft-a.real_out"
to = "ft_a.real_in"
"""


@pytest.fixture(scope="module")
def every_type(tmp_path_factory):
    d = tmp_path_factory.mktemp("every_type")
    build_test_fmu(d, "stair", STAIR_C, STAIR_XML)
    build_test_fmu(d, "feedthrough", FEEDTHROUGH_C, FEEDTHROUGH_XML)
    (d / "every.toml").write_text(EVERY_TYPE_TOML)
    built = load_system(d / "every.toml")
    return d, built, export_ssp(built, d / "every.ssp")


def test_names_are_identifiers_omsimulator_accepts_with_the_originals_kept(every_type):
    import re

    _, built, path = every_type
    root = etree.fromstring(zipfile.ZipFile(path).read("SystemStructure.ssd"))
    ns = {"ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription"}
    system = root.find("ssd:System", ns)
    assert root.get("name") == system.get("name") == "every_type"
    assert root.get("description").endswith("[wpl-mbd name: 'every-type']")
    elements = {e.get("name"): e for e in system.iterfind("ssd:Elements/ssd:Component", ns)}
    # a valid name is kept; the others are made valid, clashes numbered
    assert list(elements) == ["stair_1", "ft_a_2", "ft_a"]
    assert elements["ft_a_2"].get("description") == "every output equals its input [wpl-mbd name: 'ft-a']"
    assert elements["ft_a"].get("description") == "every output equals its input"
    assert all(re.fullmatch(OMS_IDENT, n) for n in [root.get("name"), *elements])
    assert sorted(zipfile.ZipFile(path).namelist()) == [
        "SystemStructure.ssd",
        "resources/ft_a.fmu",
        "resources/ft_a_2.fmu",
        "resources/stair_1.fmu",
    ]
    ends = {
        (c.get("startElement"), c.get("startConnector"), c.get("endElement"), c.get("endConnector"))
        for c in system.iterfind("ssd:Connections/ssd:Connection", ns)
    }
    assert ("stair_1", "counter", "ft_a_2", "int_in") in ends and ("ft_a_2", "string_out", "ft_a", "string_in") in ends


def test_the_openmodelica_annotation_names_the_fixed_step_master(every_type):
    _, built, path = every_type
    text = zipfile.ZipFile(path).read("SystemStructure.ssd").decode()
    assert 'xmlns:oms="https://raw.githubusercontent.com/OpenModelica/OMSimulator/master/schema/oms.xsd"' in text
    # in the system's own annotations (OMSimulator reads the system kind and master there), after its connections
    assert (
        '    </ssd:Connections>\n    <ssd:Annotations>\n      <ssc:Annotation type="org.openmodelica">\n'
        "        <oms:Annotations>\n          <oms:SimulationInformation>\n"
        '            <oms:FixedStepMaster description="oms-ma" stepSize="0.25"/>\n'
    ) in text
    validate_ssp(path)  # the SSP 1.0 schemas accept it (annotations are open content)


def test_connectors_are_typed_for_every_fmi_type_and_start_values_are_bound(every_type):
    import re

    _, built, path = every_type
    text = zipfile.ZipFile(path).read("SystemStructure.ssd").decode()
    compact = re.sub(r">\s+<", "><", text)
    for fragment in (
        '<ssd:Connector name="string_out" kind="output"><ssc:String/>',
        '<ssd:Connector name="string_in" kind="input"><ssc:String/>',
        '<ssd:Connector name="enum_out" kind="output"><ssc:Enumeration name="Option"/>',
        '<ssd:Connector name="bool_out" kind="output"><ssc:Boolean/>',
        '<ssd:Connector name="counter" kind="output"><ssc:Integer/>',
        '<ssd:Enumerations><ssc:Enumeration name="Option"><ssc:Item name="One" value="1"/>'
        '<ssc:Item name="Two" value="2"/><ssc:Item name="Three" value="3"/></ssc:Enumeration>',
        '<ssv:Parameter name="counter"><ssv:Integer value="4"/>',
        '<ssv:Parameter name="gain"><ssv:Real value="0.5"/>',
        '<ssv:Parameter name="string_in"><ssv:String value="hello"/>',
        '<ssv:Parameter name="enum_in"><ssv:Enumeration value="Two"/>',
        '<ssv:Parameter name="bool_in"><ssv:Boolean value="true"/>',
    ):
        assert fragment in compact, fragment
    assert (
        'type=""' not in text and text.count("<ssc:Enumeration ") == 3 + 1
    )  # ft-a.enum_out, ft_a.enum_in/out, the definition
    ssd = read_ssd(str(path), validate=True)  # fmpy opens it
    assert {e.name for e in ssd.system.elements} == {"stair_1", "ft_a_2", "ft_a"}
    # fmpy 0.3 cannot set or get String variables: its parameter set and its simulation refuse them
    with pytest.raises(
        WplError,
        match=r"parameter 'string_in' is of type String: simulate_ssp \(fmpy 0.3\) "
        r"sets Real, Integer, Boolean and Enumeration values only",
    ):
        ssp_parameter_set(path)
    with pytest.raises(Exception, match="Unsupported type: String"):
        simulate_ssp(str(path), **ssp_experiment(path))


def test_start_values_bound_in_the_ssd_run_in_fmpy(every_type, tmp_path):
    d, _, _ = every_type
    text = "connections = []\n" + EVERY_TYPE_TOML.split("[components.ft-a]")[0]
    (d / "stair_only.toml").write_text(text)
    built = load_system(d / "stair_only.toml")
    path = export_ssp(built, tmp_path / "stair.ssp")
    values = {p.name: p.value for p in ssp_parameter_set(path).parameters}
    assert values == {"stair_1.counter": 4}
    theirs = run_fmpy(path)
    ours = built.run().recorder
    n = len(theirs)
    assert n == 20  # fmpy: rows at 0, 0.25, ... 4.75 (values after each step)
    np.testing.assert_array_equal(theirs["stair_1.counter"], ours["stair-1.counter"][1 : n + 1])
    np.testing.assert_array_equal(ours["stair-1.counter"], 4 + np.floor(ours["time_s"]))
