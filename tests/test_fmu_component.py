"""FmuComponent: any FMI 2.0 co-simulation FMU behind the component protocol."""

from __future__ import annotations

import math
import shutil
import zipfile

import numpy as np
import pytest
from conftest import build_test_fmu
from fmpy.validation import validate_fmu

import wpl_mbd.components.fmu as fmu_module
from wpl_mbd.components.fmu import FmuComponent, describe_fmu, fmu_unit, load_fmu
from wpl_mbd.components.protocol import Component, ComponentDescription, Port
from wpl_mbd.components.spring_human_reference import spring_force
from wpl_mbd.errors import ComponentError, ConfigError
from wpl_mbd.fmu_build import ensure_fmu

# ----------------------------------------------------------------------------- a third-party-style FMU

LAG_C = r"""
/* first-order lag y' = (u - y) / T, exact for inputs held over the step; written for the test */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "fmi2FunctionTypes.h"
#define EXPORT __attribute__((visibility("default")))
#define STUB(name) EXPORT fmi2Status name() { return fmi2Error; }

typedef struct {
    fmi2CallbackFunctions cb;
    char name[64];
    double r[8]; /* 0 u, 1 u2, 2 y, 3 s = y + u, 4 w = u + u2, 5 T, 6 y0, 7 t_end */
    int steps, hold, terminated;
    double time;
} Lag;

static void defaults(Lag *m) {
    memset(m->r, 0, sizeof m->r);
    m->r[5] = 1.0;
    m->r[7] = 1e30;
    m->steps = m->hold = m->terminated = 0;
    m->time = 0.0;
}

EXPORT const char *fmi2GetTypesPlatform(void) { return "default"; }
EXPORT const char *fmi2GetVersion(void) { return "2.0"; }
EXPORT fmi2Status fmi2SetDebugLogging() { return fmi2OK; }
EXPORT fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid, fmi2String res,
                                     const fmi2CallbackFunctions *cb, fmi2Boolean visible, fmi2Boolean log) {
    Lag *m;
    if (type != fmi2CoSimulation || strcmp(guid, "{0f1e2d3c-lag}") != 0) return NULL;
    m = calloc(1, sizeof(Lag));
    m->cb = *cb;
    strncpy(m->name, name, sizeof m->name - 1);
    defaults(m);
    return m;
}
EXPORT void fmi2FreeInstance(fmi2Component c) { free(c); }
EXPORT fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean td, fmi2Real tol, fmi2Real t0, fmi2Boolean sd,
                                      fmi2Real stop) {
    ((Lag *)c)->time = t0;
    return fmi2OK;
}
EXPORT fmi2Status fmi2EnterInitializationMode(fmi2Component c) { return fmi2OK; }
EXPORT fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    Lag *m = (Lag *)c;
    char msg[128];
    if (!(m->r[5] > 0)) {
        snprintf(msg, sizeof msg, "T = %g must be > 0", m->r[5]);
        m->cb.logger(m->cb.componentEnvironment, m->name, fmi2Error, "logStatusError", msg);
        return fmi2Error;
    }
    m->r[2] = m->r[6];
    return fmi2OK;
}
EXPORT fmi2Status fmi2Terminate(fmi2Component c) { return fmi2OK; }
EXPORT fmi2Status fmi2Reset(fmi2Component c) { defaults((Lag *)c); return fmi2OK; }
EXPORT fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real v[]) {
    Lag *m = (Lag *)c;
    size_t k;
    m->r[3] = m->r[2] + m->r[0];
    m->r[4] = m->r[0] + m->r[1];
    for (k = 0; k < n; k++) {
        if (vr[k] > 7) return fmi2Error;
        v[k] = m->r[vr[k]];
    }
    return fmi2OK;
}
EXPORT fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Real v[]) {
    size_t k;
    for (k = 0; k < n; k++) {
        if (vr[k] > 7) return fmi2Error;
        ((Lag *)c)->r[vr[k]] = v[k];
    }
    return fmi2OK;
}
EXPORT fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Integer v[]) {
    size_t k;
    for (k = 0; k < n; k++) v[k] = ((Lag *)c)->steps;
    return fmi2OK;
}
EXPORT fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer v[]) {
    return n ? fmi2Error : fmi2OK;
}
EXPORT fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Boolean v[]) {
    size_t k;
    for (k = 0; k < n; k++) v[k] = ((Lag *)c)->hold;
    return fmi2OK;
}
EXPORT fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Boolean v[]) {
    size_t k;
    for (k = 0; k < n; k++) ((Lag *)c)->hold = v[k] ? 1 : 0;
    return fmi2OK;
}
STUB(fmi2GetString) STUB(fmi2SetString) STUB(fmi2GetFMUstate) STUB(fmi2SetFMUstate) STUB(fmi2FreeFMUstate)
STUB(fmi2SerializedFMUstateSize) STUB(fmi2SerializeFMUstate) STUB(fmi2DeSerializeFMUstate)
STUB(fmi2GetDirectionalDerivative) STUB(fmi2SetRealInputDerivatives) STUB(fmi2GetRealOutputDerivatives)
STUB(fmi2CancelStep) STUB(fmi2GetStatus) STUB(fmi2GetIntegerStatus) STUB(fmi2GetStringStatus)
EXPORT fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean noSet) {
    Lag *m = (Lag *)c;
    if (t + h > m->r[7] + 1e-12) {
        m->terminated = 1;
        return fmi2Discard;
    }
    if (!m->hold) m->r[2] = m->r[0] + (m->r[2] - m->r[0]) * exp(-h / m->r[5]);
    m->steps++;
    m->time = t + h;
    return fmi2OK;
}
EXPORT fmi2Status fmi2GetRealStatus(fmi2Component c, fmi2StatusKind s, fmi2Real *v) {
    *v = ((Lag *)c)->time;
    return s == fmi2LastSuccessfulTime ? fmi2OK : fmi2Discard;
}
EXPORT fmi2Status fmi2GetBooleanStatus(fmi2Component c, fmi2StatusKind s, fmi2Boolean *v) {
    *v = ((Lag *)c)->terminated;
    return s == fmi2Terminated ? fmi2OK : fmi2Discard;
}
"""

LAG_XML = """<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="lag" guid="{0f1e2d3c-lag}" description="first-order lag"
  variableNamingConvention="flat" generationTool="test_fmu_component.py">
  <CoSimulation modelIdentifier="lag" canHandleVariableCommunicationStepSize="true"/>
  <UnitDefinitions>
    <Unit name="m/s^2"><BaseUnit m="1" s="-2"/></Unit>
    <Unit name="s"><BaseUnit s="1"/></Unit>
  </UnitDefinitions>
  <ModelVariables>
    <ScalarVariable name="u" valueReference="0" causality="input" variability="continuous"><Real start="0"/></ScalarVariable>
    <ScalarVariable name="u2" valueReference="1" causality="input" variability="continuous"><Real unit="m/s^2" start="0"/></ScalarVariable>
    <ScalarVariable name="y" valueReference="2" causality="output" variability="continuous" initial="calculated"><Real/></ScalarVariable>
    <ScalarVariable name="s" valueReference="3" causality="output" variability="continuous" initial="calculated"><Real/></ScalarVariable>
    <ScalarVariable name="w" valueReference="4" causality="output" variability="continuous" initial="calculated"><Real/></ScalarVariable>
    <ScalarVariable name="T" valueReference="5" causality="parameter" variability="fixed" initial="exact"><Real unit="s" start="1"/></ScalarVariable>
    <ScalarVariable name="y0" valueReference="6" causality="parameter" variability="fixed" initial="exact"><Real start="0"/></ScalarVariable>
    <ScalarVariable name="t_end" valueReference="7" causality="parameter" variability="fixed" initial="exact"><Real unit="s" start="1e30"/></ScalarVariable>
    <ScalarVariable name="steps" valueReference="0" causality="output" variability="discrete" initial="calculated"><Integer/></ScalarVariable>
    <ScalarVariable name="hold" valueReference="0" causality="input" variability="discrete"><Boolean start="false"/></ScalarVariable>
  </ModelVariables>
  <ModelStructure>
    <Outputs>
      <Unknown index="3" dependencies=""/>
      <Unknown index="4" dependencies="1"/>
      <Unknown index="5"/>
      <Unknown index="9" dependencies=""/>
    </Outputs>
    <InitialUnknowns>
      <Unknown index="3"/><Unknown index="4"/><Unknown index="5"/><Unknown index="9"/>
    </InitialUnknowns>
  </ModelStructure>
</fmiModelDescription>
"""


@pytest.fixture(scope="module")
def lag_fmu(tmp_path_factory):
    return build_test_fmu(tmp_path_factory.mktemp("lag"), "lag", LAG_C, LAG_XML)


@pytest.fixture
def private_cache(tmp_path, monkeypatch):
    """An empty extraction cache for one test."""
    monkeypatch.setenv("WPL_MBD_FMU_CACHE", str(tmp_path / "cache"))
    monkeypatch.setattr(fmu_module, "_infos", {})
    return tmp_path / "cache"


def test_lag_fmu_is_valid(lag_fmu):
    assert validate_fmu(str(lag_fmu)) == []


def test_any_fmu_runs_against_its_closed_form(lag_fmu):
    T, y0, u, u2, h = 0.5, 2.0, 1.0, 3.0, 0.01
    c = FmuComponent("lag", lag_fmu, {"T": T, "y0": y0})
    c.initialize(0.0)
    for n in range(101):
        t = n * h
        c.set_inputs({"u": u, "u2": u2})
        out = c.get_outputs()
        y = u + (y0 - u) * math.exp(-t / T)
        assert out["y"] == pytest.approx(y, rel=1e-12)
        assert out["s"] == pytest.approx(y + u, rel=1e-12)
        assert out["w"] == 4.0 and out["steps"] == float(n)
        c.do_step(t, h)
    c.set_inputs({"hold": 1.0})  # a Boolean input: y freezes
    frozen = c.get_outputs()["y"]
    c.do_step(101 * h, h)
    assert c.get_outputs()["y"] == frozen and not c.terminate_requested()
    c.terminate()
    c.terminate()  # safe twice


def test_feedthrough_units_and_starts_come_from_the_model_description(lag_fmu):
    d = describe_fmu(lag_fmu)
    assert d.kind == "fmu:lag" and d.description == "first-order lag"
    assert d.input_names == ("u", "u2", "hold") and d.output_names == ("y", "s", "w", "steps")
    # y: dependencies=""; s: "u"; w: no attribute = every input
    assert d.feedthrough == {("u", "s"), ("u", "w"), ("u2", "w"), ("hold", "w")}
    assert not d.feeds_through("u", "y")
    # no unit declared: "" (unspecified, connects to any unit)
    assert [(p.name, p.unit) for p in d.inputs] == [("u", ""), ("u2", "m/s2"), ("hold", "")]
    assert [(p.name, p.unit, p.start) for p in d.parameters] == [("T", "s", 1.0), ("y0", "", 0.0), ("t_end", "s", 1e30)]
    assert all(p.start == 0.0 and not p.required for p in d.inputs)
    c = FmuComponent("lag", lag_fmu, required_inputs=["u"])
    assert c.description.input("u").required and not c.description.input("u2").required
    assert fmu_unit("N*s/m") == "N.s/m" and fmu_unit("Nm") == "N.m" and fmu_unit(None) == ""


def test_parameter_name_errors_name_the_fmu_and_the_allowed_names(lag_fmu):
    with pytest.raises(ConfigError) as err:
        FmuComponent("lag", lag_fmu, {"TT": 1.0})
    assert str(err.value) == f"{lag_fmu}: TT = 1.0: not a parameter of FMU 'lag'; parameters: T, t_end, y0"
    with pytest.raises(ConfigError) as err:
        FmuComponent("lag", lag_fmu, {"u": 1.0})
    assert (
        str(err.value)
        == f"{lag_fmu}: u = 1.0: input of FMU 'lag', not a parameter (give its value under start); parameters: T, t_end, y0"
    )
    with pytest.raises(ConfigError, match=r"T = 'fast': a number \(Real parameter of FMU 'lag'\)"):
        FmuComponent("lag", lag_fmu, {"T": "fast"})
    with pytest.raises(ConfigError, match=r"target_mode = 0.5: an integer \(Integer parameter of FMU 'spring_human'\)"):
        FmuComponent("human", "spring_human", {"target_mode": 0.5})


def test_failed_fmi_call_raises_naming_function_status_instance_and_log(lag_fmu):
    c = FmuComponent("lag", lag_fmu, {"T": -1.0})
    with pytest.raises(ComponentError) as err:
        c.initialize(0.0)
    assert str(err.value) == (
        "component 'lag' at t = 0 s: fmi2ExitInitializationMode returned fmi2Error "
        "(instance 'lag'); FMU log: T = -1 must be > 0"
    )
    c.terminate()
    h = FmuComponent("human", "msd_human", {"hand_mass_kg": -1.0}, instance_name="arm")
    with pytest.raises(
        ComponentError,
        match=r"fmi2ExitInitializationMode returned fmi2Error \(instance 'arm'\); "
        r"FMU log: hand_mass_kg = -1 must be > 0",
    ):
        h.initialize(0.0)
    h.terminate()


def test_unknown_input_is_an_error(lag_fmu):
    c = FmuComponent("lag", lag_fmu)
    c.initialize(0.0)
    with pytest.raises(
        ComponentError,
        match=r"component 'lag' at t = 0 s: set_inputs: 'nope' is not an input "
        r"of FMU 'lag'; inputs: u, u2, hold",
    ):
        c.set_inputs({"nope": 1.0})
    c.terminate()


def test_discarded_step_with_terminated_status_requests_termination(lag_fmu):
    c = FmuComponent("lag", lag_fmu, {"t_end": 0.05})
    c.initialize(0.0)
    for n in range(5):
        c.do_step(n * 0.01, 0.01)
    assert not c.terminate_requested()
    c.do_step(0.05, 0.01)
    assert c.terminate_requested()
    c.terminate()


def test_extraction_is_cached_by_file_hash(lag_fmu, private_cache, tmp_path):
    import hashlib

    first = load_fmu(lag_fmu)
    assert load_fmu(lag_fmu) is first
    copy = tmp_path / "copy.fmu"
    shutil.copy(lag_fmu, copy)
    second = load_fmu(copy)
    digest = hashlib.sha256(lag_fmu.read_bytes()).hexdigest()  # the whole SHA-256
    assert second.unzip_dir == first.unzip_dir == private_cache / digest / "fmu"
    assert sorted(p.name for p in private_cache.iterdir()) == [".lock", digest]  # the entry and the cache's lock


def test_source_only_fmu_is_compiled_on_load(private_cache, tmp_path):
    src = ensure_fmu("spring_human")
    stripped = tmp_path / "spring_sources_only.fmu"
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(stripped, "w") as zout:
        for item in zin.infolist():
            if not item.filename.startswith("binaries/"):
                zout.writestr(item, zin.read(item.filename))
    c = FmuComponent("human", stripped)
    c.initialize(0.0)
    c.set_inputs({"pos_x_m": -0.3, "pos_y_m": 0.2, "pos_z_m": 0.0})
    assert list(c.get_outputs().values()) == pytest.approx(spring_force((-0.3, 0.2, 0.0), {}), abs=1e-12)
    c.terminate()


# ----------------------------------------------------------------------------- the wpl-mbd FMUs


def test_fmu_component_spring_human_equals_the_twin():
    rng = np.random.default_rng(7)
    exp_path = dict(
        path_amplitude_m=0.18,
        path_omega_rad_per_m=math.pi / 0.28,
        path_phase_rad=0.0,
        path_offset_m=0.5,
        path_x_start_m=0.0,
        path_x_end_m=0.56,
        plane_z_m=0.0,
    )
    for params in (
        {},
        {"target_mode": 1},
        {**exp_path, "target_mode": 1, "stiffness_N_per_m": 40.0},
        {**exp_path, "target_mode": 0},
    ):
        c = FmuComponent("human", "spring_human", params)
        c.initialize(0.0)
        lo, hi = (
            (np.array([-0.9, 0.1, -0.1]), np.array([0.1, 0.8, 0.1]))
            if "path_x_start_m" not in params
            else (np.array([-0.2, 0.2, -0.1]), np.array([0.8, 0.8, 0.1]))
        )
        for i, x in enumerate(rng.uniform(lo, hi, size=(200, 3))):
            c.set_inputs(dict(zip(("pos_x_m", "pos_y_m", "pos_z_m"), x)))
            out = c.get_outputs()
            assert [out["force_x_N"], out["force_y_N"], out["force_z_N"]] == pytest.approx(
                spring_force(x, params), abs=1e-9
            )
            c.do_step(i * 1e-3, 1e-3)
        c.terminate()


def test_descriptions_of_the_wpl_fmus():
    pos = [f"pos_{a}_m" for a in "xyz"]
    force = [f"force_{a}_N" for a in "xyz"]
    spring = describe_fmu(ensure_fmu("spring_human"))
    assert spring.feedthrough == {(i, o) for i in pos for o in force}
    assert [p.unit for p in spring.inputs] == ["m"] * 3 and [p.unit for p in spring.outputs] == ["N"] * 3
    params = {p.name: (p.unit, p.start) for p in spring.parameters}
    assert params["stiffness_N_per_m"] == ("N/m", 10.0) and params["target_mode"] == ("", 0)  # an Integer: no unit
    msd = describe_fmu(ensure_fmu("msd_human"))
    assert msd.feedthrough == {
        (f"{q}_{a}_{u}", f"force_{a}_N") for a in "xyz" for q, u in (("pos", "m"), ("vel", "m_per_s"))
    }
    assert msd.input("learning").start == 1.0 and msd.input("vel_x_m_per_s").unit == "m/s"
    assert {p.name: p.unit for p in msd.parameters}["damping_N_s_per_m"] == "N.s/m"
    # the contact force uses the current robot inputs (only the perceived robot is delayed)
    assert describe_fmu(ensure_fmu("msd_human_delayed")).feedthrough == msd.feedthrough
    sensor = describe_fmu(ensure_fmu("ft_sensor"))
    assert sensor.feedthrough == frozenset() and sensor.input_names == tuple(force)
    assert {p.name: p.unit for p in sensor.parameters}["sample_rate_Hz"] == "Hz"


def test_initialize_again_resets_and_instances_are_independent():
    inputs = {"pos_x_m": -0.66, "pos_y_m": 0.4, "pos_z_m": 0.0}

    def trace(c, n=200):
        c.initialize(0.0)
        rows = []
        for i in range(n):
            c.set_inputs(inputs)
            rows.append(c.get_outputs()["force_y_N"])
            c.do_step(i * 1e-3, 1e-3)
        return rows

    a = FmuComponent("a", "msd_human", {"period_s": 1.0})
    b = FmuComponent("b", "msd_human", {"period_s": 1.0, "stiffness_N_per_m": 400.0})
    first = trace(a)
    other = trace(b)
    assert trace(a) == first  # fmi2Reset + initialisation gives the same run
    assert other != first
    assert a.get_variables(["hand_x_m", "seed"])["seed"] == 0.0
    a.terminate()
    b.terminate()


def test_inputs_set_before_initialize_are_the_initial_inputs():
    c = FmuComponent("sensor", "ft_sensor", {"noise_sigma_N": 0.0, "bias_x_N": 0.25})
    with pytest.raises(
        ComponentError, match=r"component 'sensor': get_outputs before initialize \(or after terminate\)"
    ):
        c.get_outputs()
    c.set_inputs({"force_x_N": 7.0, "force_y_N": -1.5})
    c.initialize(0.0)  # the sample at t0 is taken in initialisation mode from these inputs
    assert c.get_outputs() == {"measured_force_x_N": 7.25, "measured_force_y_N": -1.5, "measured_force_z_N": 0.0}
    c.terminate()


def test_ft_sensor_takes_its_first_sample_from_the_connected_inputs_at_t0_like_fmpy():
    from fmpy import simulate_fmu

    from wpl_mbd.components.protocol import Component, ComponentDescription, Port
    from wpl_mbd.cosim import Connection, Master, System

    def force(k):  # N, piecewise constant; u(0) = (3, 1, -2)
        return 3.0 + k // 7, 1.0, -2.0 + 0.5 * (k // 5)

    class Force(Component):
        description = ComponentDescription(
            "force", (), tuple(Port(f"force_{a}_N", "N") for a in "xyz"), feedthrough=frozenset()
        )

        def initialize(self, t0):
            self.k = 0

        def set_inputs(self, values):
            pass

        def get_outputs(self):
            return dict(zip((f"force_{a}_N" for a in "xyz"), force(self.k)))

        def do_step(self, t, h):
            self.k += 1

    params = {"noise_sigma_N": 0.0, "delay_s": 0.0, "quantum_N": 0.0}
    sensor = FmuComponent("sensor", "ft_sensor", params)
    system = System([sensor, Force("src")], [Connection(f"src.force_{a}_N", f"sensor.force_{a}_N") for a in "xyz"])
    master = Master(system, 0.001)
    master.initialize(0.0)
    master.run(40)
    master.finish()
    master.terminate()
    ours = master.recorder
    # the 100 Hz sample at t0 (rows t = 0 .. 9 ms) is u(0), set in initialisation mode
    for a, u0 in zip("xyz", force(0)):
        assert ours[f"sensor.measured_force_{a}_N"][:10].tolist() == [u0] * 10
    h, n = 0.001, 41
    signals = np.array(
        [(k * h, *force(k)) for k in range(n)],
        dtype=[("time", float), ("force_x_N", float), ("force_y_N", float), ("force_z_N", float)],
    )
    names = [f"measured_force_{a}_N" for a in "xyz"]
    theirs = simulate_fmu(
        str(sensor.info.path), stop_time=40 * h, output_interval=h, input=signals, start_values=params, output=names
    )
    assert len(theirs) == len(ours) == n
    for name in names:  # no feedthrough: row for row
        np.testing.assert_array_equal(theirs[name], ours[f"sensor.{name}"], err_msg=name)
    # later samples (t = 10 j ms) are taken inside the step that ends there, from the input held over it
    held = [force(0) if k < 10 else force(10 * (k // 10) - 1) for k in range(n)]
    for i, a in enumerate("xyz"):
        assert ours[f"sensor.measured_force_{a}_N"].tolist() == [f[i] for f in held]


def test_an_fmu_variable_without_a_unit_connects_to_any_unit_but_declared_units_must_match(lag_fmu):
    from wpl_mbd.cosim import Connection, System
    from wpl_mbd.errors import ConnectionError_

    class Force(Component):
        description = ComponentDescription(
            "force", (), (Port("f_N", "N"), Port("a_m_per_s2", "m/s2")), feedthrough=frozenset()
        )

        def initialize(self, t0):
            pass

        def set_inputs(self, values):
            pass

        def get_outputs(self):
            return {"f_N": 1.0, "a_m_per_s2": 2.0}

        def do_step(self, t, h):
            pass

    # lag.u declares no unit (FMI 2.0: unspecified): a force may feed it
    System([Force("src"), FmuComponent("lag", lag_fmu)], [Connection("src.f_N", "lag.u")])
    # lag.u2 declares m/s2: a force may not
    with pytest.raises(ConnectionError_, match=r"unit mismatch: 'src.f_N' is in 'N', 'lag.u2' in 'm/s2'"):
        System([Force("src"), FmuComponent("lag", lag_fmu)], [Connection("src.f_N", "lag.u2")])
