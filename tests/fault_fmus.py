"""Test FMUs (C, FMI 2.0 co-simulation) that fail hard at a given time: segfault, abort, exit(3), hang.

Each outputs ``y`` = its own time (the end of the last step, t + h) and has one parameter
``fail_time_s``: the first ``fmi2DoStep`` with ``t >= fail_time_s`` faults (the hanging one
first writes "fault_hang: hanging" to stderr). Built with the
project's compiler call (``conftest.build_test_fmu``).
"""

from __future__ import annotations

from pathlib import Path

from conftest import build_test_fmu

FAULTS = {
    "segv": "*(volatile int *)0 = 1;",
    "abort": "abort();",
    "exit": "exit(3);",
    "hang": 'fputs("fault_hang: hanging\\n", stderr); fflush(stderr); for (;;) pause();',
}

C_SOURCE = r"""
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>
#include "fmi2FunctionTypes.h"
#define EXPORT __attribute__((visibility("default")))
#define STUB(name) EXPORT fmi2Status name() { return fmi2Error; }

typedef struct { double u, y, fail_time, time; } Fault;

EXPORT const char *fmi2GetTypesPlatform(void) { return "default"; }
EXPORT const char *fmi2GetVersion(void) { return "2.0"; }
EXPORT fmi2Status fmi2SetDebugLogging() { return fmi2OK; }
EXPORT fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid, fmi2String res,
                                     const fmi2CallbackFunctions *cb, fmi2Boolean visible, fmi2Boolean log) {
    Fault *m = calloc(1, sizeof(Fault));
    m->fail_time = 1e300;
    return m;
}
EXPORT void fmi2FreeInstance(fmi2Component c) { free(c); }
EXPORT fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean td, fmi2Real tol, fmi2Real t0, fmi2Boolean sd,
                                      fmi2Real stop) {
    ((Fault *)c)->time = t0;
    ((Fault *)c)->y = t0;
    return fmi2OK;
}
EXPORT fmi2Status fmi2EnterInitializationMode(fmi2Component c) { return fmi2OK; }
EXPORT fmi2Status fmi2ExitInitializationMode(fmi2Component c) { return fmi2OK; }
EXPORT fmi2Status fmi2Terminate(fmi2Component c) { return fmi2OK; }
EXPORT fmi2Status fmi2Reset(fmi2Component c) { ((Fault *)c)->time = 0; ((Fault *)c)->y = 0; return fmi2OK; }
EXPORT fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real v[]) {
    Fault *m = (Fault *)c;
    size_t k;
    for (k = 0; k < n; k++) v[k] = vr[k] == 0 ? m->u : vr[k] == 1 ? m->y : m->fail_time;
    return fmi2OK;
}
EXPORT fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Real v[]) {
    Fault *m = (Fault *)c;
    size_t k;
    for (k = 0; k < n; k++) {
        if (vr[k] == 0) m->u = v[k];
        else if (vr[k] == 2) m->fail_time = v[k];
        else return fmi2Error;
    }
    return fmi2OK;
}
STUB(fmi2GetInteger) STUB(fmi2SetInteger) STUB(fmi2GetBoolean) STUB(fmi2SetBoolean)
STUB(fmi2GetString) STUB(fmi2SetString) STUB(fmi2GetFMUstate) STUB(fmi2SetFMUstate) STUB(fmi2FreeFMUstate)
STUB(fmi2SerializedFMUstateSize) STUB(fmi2SerializeFMUstate) STUB(fmi2DeSerializeFMUstate)
STUB(fmi2GetDirectionalDerivative) STUB(fmi2SetRealInputDerivatives) STUB(fmi2GetRealOutputDerivatives)
STUB(fmi2CancelStep) STUB(fmi2GetStatus) STUB(fmi2GetRealStatus) STUB(fmi2GetIntegerStatus)
STUB(fmi2GetStringStatus)
EXPORT fmi2Status fmi2GetBooleanStatus(fmi2Component c, fmi2StatusKind s, fmi2Boolean *v) {
    *v = 0;
    return fmi2Discard;
}
EXPORT fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean noSet) {
    Fault *m = (Fault *)c;
    if (t >= m->fail_time) { FAULT }
    m->time = t + h;
    m->y = m->time;
    return fmi2OK;
}
"""

XML = """<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="{name}" guid="{{fault-{name}}}" description="fails at fail_time_s"
  variableNamingConvention="flat" generationTool="tests/fault_fmus.py">
  <CoSimulation modelIdentifier="{name}" canHandleVariableCommunicationStepSize="true"/>
  <UnitDefinitions><Unit name="s"><BaseUnit s="1"/></Unit></UnitDefinitions>
  <ModelVariables>
    <ScalarVariable name="u" valueReference="0" causality="input" variability="continuous"><Real start="0"/></ScalarVariable>
    <ScalarVariable name="y" valueReference="1" causality="output" variability="continuous" initial="calculated"><Real unit="s"/></ScalarVariable>
    <ScalarVariable name="fail_time_s" valueReference="2" causality="parameter" variability="fixed" initial="exact"><Real unit="s" start="1e300"/></ScalarVariable>
  </ModelVariables>
  <ModelStructure>
    <Outputs><Unknown index="2" dependencies=""/></Outputs>
    <InitialUnknowns><Unknown index="2"/></InitialUnknowns>
  </ModelStructure>
</fmiModelDescription>
"""


def build_fault_fmu(directory: Path, fault: str) -> Path:
    """``fault_<fault>.fmu`` in ``directory`` (fault: segv, abort, exit, hang)."""
    name = f"fault_{fault}"
    return build_test_fmu(directory, name, C_SOURCE.replace("FAULT", FAULTS[fault]), XML.format(name=name))


def system_file(
    directory: Path,
    fmu: Path,
    fail_time_s: float,
    step_s: float,
    stop_time_s: float,
    isolate: bool = False,
    step_timeout_s: float | None = None,
) -> Path:
    """An FMU-only system file running ``fmu`` alone."""
    iso = "isolate = true\n" if isolate else ""
    if step_timeout_s is not None:
        iso += f"step_timeout_s = {step_timeout_s!r}\n"
    path = Path(directory) / f"{fmu.stem}-{'iso' if isolate else 'plain'}.toml"
    path.write_text(f"""connections = []

[system]
name = "{fmu.stem}"
description = "a test FMU failing at t = {fail_time_s} s"
step_s = {step_s!r}
stop_time_s = {stop_time_s!r}

[components.f]
kind = "fmu"
model = "{fmu}"
{iso}parameters = {{ fail_time_s = {fail_time_s!r} }}
""")
    return path
