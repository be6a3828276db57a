"""Two FMI 2.0 co-simulation FMUs shaped like the Modelica Reference FMUs, written for the tests.

``stair``: like Reference ``Stair``: an Integer output ``counter`` (``initial="exact"``, start
1) that counts up by one at every full second; when it reaches 10 the FMU ends the run
(``fmi2DoStep`` returns ``fmi2Discard`` with ``fmi2Terminated`` set, last successful time = the
event time).

``feedthrough``: like Reference ``Feedthrough``: one input and one output of each FMI type
(Real, Integer, Boolean, String, Enumeration ``Option``), each output equal to its input at the
same point (direct feedthrough; ``real_out = gain * real_in`` with the parameter ``gain``,
declared min 0.5, max 1), and ``real_in_at_init``, the value of ``real_in`` when
``fmi2ExitInitializationMode`` was called (shows whether a master sets inputs in
initialisation mode).
"""

from __future__ import annotations

COMMON_C = r"""
#include <math.h>
#include <stdlib.h>
#include <string.h>
#include "fmi2FunctionTypes.h"
#define API __attribute__((visibility("default")))
#define NOT_SUPPORTED(f) API fmi2Status f() { return fmi2Error; }
API const char *fmi2GetTypesPlatform(void) { return "default"; }
API const char *fmi2GetVersion(void) { return "2.0"; }
API fmi2Status fmi2SetDebugLogging() { return fmi2OK; }
NOT_SUPPORTED(fmi2GetFMUstate) NOT_SUPPORTED(fmi2SetFMUstate) NOT_SUPPORTED(fmi2FreeFMUstate)
NOT_SUPPORTED(fmi2SerializedFMUstateSize) NOT_SUPPORTED(fmi2SerializeFMUstate) NOT_SUPPORTED(fmi2DeSerializeFMUstate)
NOT_SUPPORTED(fmi2GetDirectionalDerivative) NOT_SUPPORTED(fmi2SetRealInputDerivatives)
NOT_SUPPORTED(fmi2GetRealOutputDerivatives) NOT_SUPPORTED(fmi2CancelStep) NOT_SUPPORTED(fmi2GetStatus)
NOT_SUPPORTED(fmi2GetIntegerStatus) NOT_SUPPORTED(fmi2GetStringStatus)
"""

STAIR_C = (
    COMMON_C
    + r"""
typedef struct { int counter, terminated; double time, next_event; } Stair;

API fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid, fmi2String res,
                                  const fmi2CallbackFunctions *cb, fmi2Boolean visible, fmi2Boolean log) {
    Stair *m;
    if (type != fmi2CoSimulation || strcmp(guid, "{5a1d7e00-stair}") != 0) return NULL;
    m = calloc(1, sizeof(Stair));
    m->counter = 1;
    return m;
}
API void fmi2FreeInstance(fmi2Component c) { free(c); }
API fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean td, fmi2Real tol, fmi2Real t0, fmi2Boolean sd,
                                   fmi2Real stop) {
    Stair *m = (Stair *)c;
    m->time = t0;
    m->next_event = floor(t0) + 1.0;
    return fmi2OK;
}
API fmi2Status fmi2EnterInitializationMode(fmi2Component c) { return fmi2OK; }
API fmi2Status fmi2ExitInitializationMode(fmi2Component c) { return fmi2OK; }
API fmi2Status fmi2Terminate(fmi2Component c) { return fmi2OK; }
API fmi2Status fmi2Reset(fmi2Component c) { memset(c, 0, sizeof(Stair)); ((Stair *)c)->counter = 1; return fmi2OK; }
API fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean noSet) {
    Stair *m = (Stair *)c;
    if (m->terminated) return fmi2Error;
    while (m->next_event <= t + h + 1e-9) {
        m->time = m->next_event;
        m->next_event += 1.0;
        m->counter++;
        if (m->counter >= 10) {
            m->terminated = 1;
            return fmi2Discard;
        }
    }
    m->time = t + h;
    return fmi2OK;
}
API fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real v[]) {
    size_t k;
    for (k = 0; k < n; k++) {
        if (vr[k] != 0) return fmi2Error;
        v[k] = ((Stair *)c)->time;
    }
    return fmi2OK;
}
API fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Real v[]) {
    return n ? fmi2Error : fmi2OK;
}
API fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Integer v[]) {
    size_t k;
    for (k = 0; k < n; k++) {
        if (vr[k] != 1) return fmi2Error;
        v[k] = ((Stair *)c)->counter;
    }
    return fmi2OK;
}
API fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer v[]) {
    size_t k;
    for (k = 0; k < n; k++) {
        if (vr[k] != 1) return fmi2Error;
        ((Stair *)c)->counter = v[k];
    }
    return fmi2OK;
}
API fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Boolean v[]) {
    return n ? fmi2Error : fmi2OK;
}
API fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Boolean v[]) {
    return n ? fmi2Error : fmi2OK;
}
API fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2String v[]) {
    return n ? fmi2Error : fmi2OK;
}
API fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2String v[]) {
    return n ? fmi2Error : fmi2OK;
}
API fmi2Status fmi2GetBooleanStatus(fmi2Component c, fmi2StatusKind s, fmi2Boolean *v) {
    *v = ((Stair *)c)->terminated;
    return s == fmi2Terminated ? fmi2OK : fmi2Discard;
}
API fmi2Status fmi2GetRealStatus(fmi2Component c, fmi2StatusKind s, fmi2Real *v) {
    *v = ((Stair *)c)->time;
    return s == fmi2LastSuccessfulTime ? fmi2OK : fmi2Discard;
}
"""
)

STAIR_XML = """<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="stair" guid="{5a1d7e00-stair}"
  description="counts up every second, ends the run at 10" variableNamingConvention="flat"
  generationTool="tests/reference_like_fmus.py">
  <CoSimulation modelIdentifier="stair" canHandleVariableCommunicationStepSize="true"/>
  <ModelVariables>
    <ScalarVariable name="time" valueReference="0" causality="independent" variability="continuous"><Real/></ScalarVariable>
    <ScalarVariable name="counter" valueReference="1" causality="output" variability="discrete" initial="exact"><Integer start="1"/></ScalarVariable>
  </ModelVariables>
  <ModelStructure>
    <Outputs><Unknown index="2" dependencies=""/></Outputs>
  </ModelStructure>
</fmiModelDescription>
"""

FEEDTHROUGH_C = (
    COMMON_C
    + r"""
enum { GAIN, REAL_IN, REAL_OUT, REAL_AT_INIT, NREAL };
enum { INT_IN, INT_OUT, ENUM_IN, ENUM_OUT, NINT };
enum { BOOL_IN, BOOL_OUT, NBOOL };
typedef struct { double r[NREAL]; int i[NINT]; int b[NBOOL]; char *s; } Feed;

static void defaults(Feed *m) {
    free(m->s);
    memset(m, 0, sizeof *m);
    m->r[GAIN] = 0.75;
    m->i[ENUM_IN] = 1;
    m->s = calloc(1, 1);
}
static void outputs(Feed *m) {
    m->r[REAL_OUT] = m->r[GAIN] * m->r[REAL_IN];
    m->i[INT_OUT] = m->i[INT_IN];
    m->i[ENUM_OUT] = m->i[ENUM_IN];
    m->b[BOOL_OUT] = m->b[BOOL_IN];
}
API fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid, fmi2String res,
                                  const fmi2CallbackFunctions *cb, fmi2Boolean visible, fmi2Boolean log) {
    Feed *m;
    if (type != fmi2CoSimulation || strcmp(guid, "{5a1d7e01-feedthrough}") != 0) return NULL;
    m = calloc(1, sizeof(Feed));
    defaults(m);
    return m;
}
API void fmi2FreeInstance(fmi2Component c) { free(((Feed *)c)->s); free(c); }
API fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean td, fmi2Real tol, fmi2Real t0, fmi2Boolean sd,
                                   fmi2Real stop) { return fmi2OK; }
API fmi2Status fmi2EnterInitializationMode(fmi2Component c) { return fmi2OK; }
API fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    Feed *m = (Feed *)c;
    m->r[REAL_AT_INIT] = m->r[REAL_IN];
    return fmi2OK;
}
API fmi2Status fmi2Terminate(fmi2Component c) { return fmi2OK; }
API fmi2Status fmi2Reset(fmi2Component c) { defaults((Feed *)c); return fmi2OK; }
API fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean noSet) { return fmi2OK; }
#define GETSET(T, arr, n)                                                                              \
API fmi2Status fmi2Get##T(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2##T v[]) {   \
    Feed *m = (Feed *)c; size_t k;                                                                     \
    outputs(m);                                                                                        \
    for (k = 0; k < nvr; k++) {                                                                        \
        if (vr[k] >= n) return fmi2Error;                                                              \
        v[k] = m->arr[vr[k]];                                                                          \
    }                                                                                                  \
    return fmi2OK;                                                                                     \
}                                                                                                      \
API fmi2Status fmi2Set##T(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2##T v[]) { \
    Feed *m = (Feed *)c; size_t k;                                                                     \
    for (k = 0; k < nvr; k++) {                                                                        \
        if (vr[k] >= n) return fmi2Error;                                                              \
        m->arr[vr[k]] = v[k];                                                                          \
    }                                                                                                  \
    return fmi2OK;                                                                                     \
}
GETSET(Real, r, NREAL)
GETSET(Integer, i, NINT)
GETSET(Boolean, b, NBOOL)
API fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2String v[]) {
    size_t k;
    for (k = 0; k < n; k++) {
        if (vr[k] > 1) return fmi2Error;
        v[k] = ((Feed *)c)->s;
    }
    return fmi2OK;
}
API fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2String v[]) {
    Feed *m = (Feed *)c;
    size_t k;
    for (k = 0; k < n; k++) {
        if (vr[k] != 0 || v[k] == NULL) return fmi2Error;
        free(m->s);
        m->s = malloc(strlen(v[k]) + 1);
        strcpy(m->s, v[k]);
    }
    return fmi2OK;
}
API fmi2Status fmi2GetBooleanStatus(fmi2Component c, fmi2StatusKind s, fmi2Boolean *v) {
    *v = fmi2False;
    return s == fmi2Terminated ? fmi2OK : fmi2Discard;
}
API fmi2Status fmi2GetRealStatus(fmi2Component c, fmi2StatusKind s, fmi2Real *v) { return fmi2Discard; }
"""
)

FEEDTHROUGH_XML = """<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="feedthrough" guid="{5a1d7e01-feedthrough}"
  description="every output equals its input" variableNamingConvention="flat"
  generationTool="tests/reference_like_fmus.py">
  <CoSimulation modelIdentifier="feedthrough" canHandleVariableCommunicationStepSize="true"/>
  <TypeDefinitions>
    <SimpleType name="Option">
      <Enumeration><Item name="One" value="1"/><Item name="Two" value="2"/><Item name="Three" value="3"/></Enumeration>
    </SimpleType>
  </TypeDefinitions>
  <ModelVariables>
    <ScalarVariable name="gain" valueReference="0" causality="parameter" variability="fixed" initial="exact"><Real start="0.75" min="0.5" max="1"/></ScalarVariable>
    <ScalarVariable name="real_in" valueReference="1" causality="input" variability="continuous"><Real start="0"/></ScalarVariable>
    <ScalarVariable name="real_out" valueReference="2" causality="output" variability="continuous" initial="calculated"><Real/></ScalarVariable>
    <ScalarVariable name="real_in_at_init" valueReference="3" causality="output" variability="discrete" initial="calculated"><Real/></ScalarVariable>
    <ScalarVariable name="int_in" valueReference="0" causality="input" variability="discrete"><Integer start="0" min="-100" max="100"/></ScalarVariable>
    <ScalarVariable name="int_out" valueReference="1" causality="output" variability="discrete" initial="calculated"><Integer/></ScalarVariable>
    <ScalarVariable name="enum_in" valueReference="2" causality="input" variability="discrete"><Enumeration declaredType="Option" start="1"/></ScalarVariable>
    <ScalarVariable name="enum_out" valueReference="3" causality="output" variability="discrete" initial="calculated"><Enumeration declaredType="Option"/></ScalarVariable>
    <ScalarVariable name="bool_in" valueReference="0" causality="input" variability="discrete"><Boolean start="false"/></ScalarVariable>
    <ScalarVariable name="bool_out" valueReference="1" causality="output" variability="discrete" initial="calculated"><Boolean/></ScalarVariable>
    <ScalarVariable name="string_in" valueReference="0" causality="input" variability="discrete"><String start=""/></ScalarVariable>
    <ScalarVariable name="string_out" valueReference="1" causality="output" variability="discrete" initial="calculated"><String/></ScalarVariable>
  </ModelVariables>
  <ModelStructure>
    <Outputs>
      <Unknown index="3" dependencies="2"/>
      <Unknown index="4" dependencies=""/>
      <Unknown index="6" dependencies="5"/>
      <Unknown index="8" dependencies="7"/>
      <Unknown index="10" dependencies="9"/>
      <Unknown index="12" dependencies="11"/>
    </Outputs>
    <InitialUnknowns>
      <Unknown index="3" dependencies="1 2"/>
      <Unknown index="4" dependencies="2"/>
      <Unknown index="6" dependencies="5"/>
      <Unknown index="8" dependencies="7"/>
      <Unknown index="10" dependencies="9"/>
      <Unknown index="12" dependencies="11"/>
    </InitialUnknowns>
  </ModelStructure>
</fmiModelDescription>
"""
