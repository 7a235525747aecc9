"""Edges of FMI the master's layer (cosim/fmi/) must take, on fixture FMUs of our own (C, built
here against fmpy's headers) made to show each one, as the Modelica Association's Reference
FMUs showed them (docs/fmi-support.md):

- Edges (FMI 2.0, model exchange and co-simulation in one binary): a state x' = u + k + 10 b + g
  with a continuous input u and discrete inputs k (Integer), b (Boolean), g (discrete Real),
  which it refuses outside initialization and event mode as the standard says; a counter
  (Integer output, from 1) stepped by time events at t = period, 2 period, ... and handled
  only at or after its time (strictly: an event handled early does not count); Boolean output
  `odd`, Real output `event_time` (when the last event was handled), String output `label`;
  at t_end it ends the simulation (ME: terminateSimulation in the event iteration; CS:
  fmi2DoStep returns fmi2Discard with fmi2Terminated and the last successful time).
- Edges3 (FMI 3.0 co-simulation): the counter as an Int32 output, and fmi3DoStep's
  terminateSimulation at t_end (with earlyReturn and lastSuccessfulTime mid-step).
"""
from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

from cosim.engine.master import Master, MasterOptions
from cosim.engine.system import Connection, InstanceSpec, System
from cosim.fmi import FmuTerminated, instantiate, load_model
from tests.c_fmus import build_c_fmu

pytestmark = pytest.mark.skipif(shutil.which("gcc") is None, reason="needs gcc")

EDGES_GUID = "{9c1e77a2-edges-4f00-8d2e-000000000018}"
EDGES_C = r"""
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "fmi2Functions.h"

#define GUID "%GUID%"
enum { VR_X = 1, VR_COUNTER = 2, VR_ODD = 3, VR_EVENT_TIME = 4, VR_LABEL = 5, VR_DERX = 6,
       VR_PERIOD = 10, VR_T_END = 11, VR_U = 20, VR_K = 21, VR_B = 22, VR_G = 23 };
typedef enum { M_INSTANTIATED, M_INIT, M_EVENT, M_CONT, M_STEP } Mode;
typedef struct {
    fmi2CallbackFunctions cb;
    char name[64];
    int me, counter, k, b, terminated;
    Mode mode;
    double time, x, u, g, period, t_end, next_event, event_time;
} Model;

static fmi2Status refuse(Model *m, const char *fn, const char *what) {
    if (m->cb.logger) m->cb.logger(m->cb.componentEnvironment, m->name, fmi2Error, "logStatusError",
                                   "%s: %s can only be set in initialization or event mode", fn, what);
    return fmi2Error;
}
static int discrete_ok(Model *m) { return !m->me || m->mode == M_INSTANTIATED || m->mode == M_INIT || m->mode == M_EVENT; }
static double der(const Model *m) { return m->u + m->k + 10.0 * m->b + m->g; }
static void advance(Model *m, double t1) { m->x += (t1 - m->time) * der(m); m->time = t1; }
static void count(Model *m) { m->counter += 1; m->event_time = m->time; m->next_event = m->period * m->counter; }

const char* fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char* fmi2GetVersion(void) { return fmi2Version; }
fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n, const fmi2String cat[]) { return fmi2OK; }

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String location, const fmi2CallbackFunctions* functions,
                              fmi2Boolean visible, fmi2Boolean loggingOn) {
    Model *m;
    if (strcmp(fmuGUID, GUID) != 0) return NULL;
    m = calloc(1, sizeof *m);
    m->cb = *functions;
    strncpy(m->name, instanceName, sizeof m->name - 1);
    m->me = fmuType == fmi2ModelExchange;
    m->counter = 1; m->period = 1.0; m->t_end = 1e300;
    return m;
}
void fmi2FreeInstance(fmi2Component c) { free(c); }
fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean tolDef, fmi2Real tol, fmi2Real start,
                               fmi2Boolean stopDef, fmi2Real stop) { ((Model*)c)->time = start; return fmi2OK; }
fmi2Status fmi2EnterInitializationMode(fmi2Component c) { ((Model*)c)->mode = M_INIT; return fmi2OK; }
fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    Model *m = c;
    m->next_event = m->period * m->counter;
    m->mode = m->me ? M_EVENT : M_STEP;
    return fmi2OK;
}
fmi2Status fmi2Terminate(fmi2Component c) { return fmi2OK; }
fmi2Status fmi2Reset(fmi2Component c) { return fmi2Error; }

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real v[]) {
    Model *m = c; size_t i;
    for (i = 0; i < n; i++) switch (vr[i]) {
        case VR_X: v[i] = m->x; break;            case VR_EVENT_TIME: v[i] = m->event_time; break;
        case VR_DERX: v[i] = der(m); break;       case VR_PERIOD: v[i] = m->period; break;
        case VR_T_END: v[i] = m->t_end; break;    case VR_U: v[i] = m->u; break;
        case VR_G: v[i] = m->g; break;            default: return fmi2Error; }
    return fmi2OK;
}
fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Real v[]) {
    Model *m = c; size_t i;
    for (i = 0; i < n; i++) switch (vr[i]) {
        case VR_U: m->u = v[i]; break;
        case VR_G: if (!discrete_ok(m)) return refuse(m, "fmi2SetReal", "the discrete input g"); m->g = v[i]; break;
        case VR_PERIOD: m->period = v[i]; break;  case VR_T_END: m->t_end = v[i]; break;
        default: return fmi2Error; }
    return fmi2OK;
}
fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Integer v[]) {
    Model *m = c; size_t i;
    for (i = 0; i < n; i++) { if (vr[i] == VR_COUNTER) v[i] = m->counter; else if (vr[i] == VR_K) v[i] = m->k; else return fmi2Error; }
    return fmi2OK;
}
fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer v[]) {
    Model *m = c; size_t i;
    for (i = 0; i < n; i++) {
        if (vr[i] != VR_K) return fmi2Error;
        if (!discrete_ok(m)) return refuse(m, "fmi2SetInteger", "the discrete input k");
        m->k = v[i];
    }
    return fmi2OK;
}
fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Boolean v[]) {
    Model *m = c; size_t i;
    for (i = 0; i < n; i++) { if (vr[i] == VR_ODD) v[i] = m->counter % 2; else if (vr[i] == VR_B) v[i] = m->b; else return fmi2Error; }
    return fmi2OK;
}
fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Boolean v[]) {
    Model *m = c; size_t i;
    for (i = 0; i < n; i++) {
        if (vr[i] != VR_B) return fmi2Error;
        if (!discrete_ok(m)) return refuse(m, "fmi2SetBoolean", "the discrete input b");
        m->b = v[i] != 0;
    }
    return fmi2OK;
}
fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2String v[]) {
    Model *m = c; size_t i;
    for (i = 0; i < n; i++) { if (vr[i] != VR_LABEL) return fmi2Error; v[i] = m->counter % 2 ? "odd" : "even"; }
    return fmi2OK;
}

/* model exchange */
fmi2Status fmi2EnterEventMode(fmi2Component c) { ((Model*)c)->mode = M_EVENT; return fmi2OK; }
fmi2Status fmi2NewDiscreteStates(fmi2Component c, fmi2EventInfo* info) {
    Model *m = c;
    if (m->time >= m->next_event) count(m);          /* strictly at or after the event time */
    info->newDiscreteStatesNeeded = fmi2False;
    info->terminateSimulation = m->time >= m->t_end;
    info->nominalsOfContinuousStatesChanged = fmi2False;
    info->valuesOfContinuousStatesChanged = fmi2False;
    info->nextEventTimeDefined = fmi2True;
    info->nextEventTime = m->next_event < m->t_end || m->time >= m->t_end ? m->next_event : m->t_end;
    return fmi2OK;
}
fmi2Status fmi2EnterContinuousTimeMode(fmi2Component c) { ((Model*)c)->mode = M_CONT; return fmi2OK; }
fmi2Status fmi2CompletedIntegratorStep(fmi2Component c, fmi2Boolean noSet, fmi2Boolean* enterEvent,
                                       fmi2Boolean* terminate) {
    *enterEvent = fmi2False; *terminate = fmi2False; return fmi2OK;
}
fmi2Status fmi2SetTime(fmi2Component c, fmi2Real t) { ((Model*)c)->time = t; return fmi2OK; }
fmi2Status fmi2SetContinuousStates(fmi2Component c, const fmi2Real x[], size_t n) { ((Model*)c)->x = x[0]; return fmi2OK; }
fmi2Status fmi2GetDerivatives(fmi2Component c, fmi2Real d[], size_t n) { d[0] = der(c); return fmi2OK; }
fmi2Status fmi2GetEventIndicators(fmi2Component c, fmi2Real z[], size_t n) { return fmi2OK; }
fmi2Status fmi2GetContinuousStates(fmi2Component c, fmi2Real x[], size_t n) { x[0] = ((Model*)c)->x; return fmi2OK; }
fmi2Status fmi2GetNominalsOfContinuousStates(fmi2Component c, fmi2Real x[], size_t n) { x[0] = 1.0; return fmi2OK; }

/* co-simulation: exact integration, events inside the step at their time */
fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean noSet) {
    Model *m = c;
    double t1 = t + h, eps = 1e-12 * (1.0 + fabs(t1));
    if (m->terminated) return fmi2Error;
    for (;;) {
        double next = m->next_event < m->t_end ? m->next_event : m->t_end;
        if (next > t1 + eps) break;
        advance(m, next);
        if (m->next_event <= m->time) count(m);
        if (m->time >= m->t_end) { m->terminated = 1; return fmi2Discard; }
    }
    advance(m, t1);
    return fmi2OK;
}
fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean* v) {
    if (s != fmi2Terminated) return fmi2Discard;
    *v = ((Model*)c)->terminated; return fmi2OK;
}
fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real* v) {
    if (s != fmi2LastSuccessfulTime) return fmi2Discard;
    *v = ((Model*)c)->time; return fmi2OK;
}
""".replace("%GUID%", EDGES_GUID)

EDGES_MD = f"""<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="Edges" guid="{EDGES_GUID}"
  generationTool="tests/test_fmi_edges.py" numberOfEventIndicators="0">
  <ModelExchange modelIdentifier="Edges"/>
  <CoSimulation modelIdentifier="Edges" canHandleVariableCommunicationStepSize="true"/>
  <ModelVariables>
    <ScalarVariable name="x" valueReference="1" causality="output" variability="continuous" initial="exact"><Real start="0.0"/></ScalarVariable>
    <ScalarVariable name="der(x)" valueReference="6" causality="local" variability="continuous" initial="calculated"><Real derivative="1"/></ScalarVariable>
    <ScalarVariable name="counter" valueReference="2" causality="output" variability="discrete" initial="exact"><Integer start="1"/></ScalarVariable>
    <ScalarVariable name="odd" valueReference="3" causality="output" variability="discrete" initial="calculated"><Boolean/></ScalarVariable>
    <ScalarVariable name="event_time" valueReference="4" causality="output" variability="discrete" initial="calculated"><Real/></ScalarVariable>
    <ScalarVariable name="label" valueReference="5" causality="output" variability="discrete" initial="calculated"><String/></ScalarVariable>
    <ScalarVariable name="period" valueReference="10" causality="parameter" variability="fixed" initial="exact"><Real start="1.0"/></ScalarVariable>
    <ScalarVariable name="t_end" valueReference="11" causality="parameter" variability="fixed" initial="exact"><Real start="1e300"/></ScalarVariable>
    <ScalarVariable name="u" valueReference="20" causality="input" variability="continuous"><Real start="0.0"/></ScalarVariable>
    <ScalarVariable name="k" valueReference="21" causality="input" variability="discrete"><Integer start="0"/></ScalarVariable>
    <ScalarVariable name="b" valueReference="22" causality="input" variability="discrete"><Boolean start="false"/></ScalarVariable>
    <ScalarVariable name="g" valueReference="23" causality="input" variability="discrete"><Real start="0.0"/></ScalarVariable>
  </ModelVariables>
  <ModelStructure>
    <Outputs><Unknown index="1"/><Unknown index="3"/><Unknown index="4"/><Unknown index="5"/><Unknown index="6"/></Outputs>
    <Derivatives><Unknown index="2"/></Derivatives>
  </ModelStructure>
</fmiModelDescription>
"""

EDGES3_TOKEN = "{edges3-0000-4000-8000-000000000018}"
EDGES3_C = r"""
#include <math.h>
#include <stdlib.h>
#include <string.h>
#include "fmi3Functions.h"

#define TOKEN "%TOKEN%"
typedef struct { double time, t_end; int counter; } Model;

const char* fmi3GetVersion(void) { return fmi3Version; }
fmi3Status fmi3SetDebugLogging(fmi3Instance i, fmi3Boolean on, size_t n, const fmi3String cat[]) { return fmi3OK; }
fmi3Instance fmi3InstantiateCoSimulation(fmi3String instanceName, fmi3String token, fmi3String resources,
        fmi3Boolean visible, fmi3Boolean loggingOn, fmi3Boolean eventModeUsed, fmi3Boolean earlyReturnAllowed,
        const fmi3ValueReference required[], size_t nRequired, fmi3InstanceEnvironment env,
        fmi3LogMessageCallback logMessage, fmi3IntermediateUpdateCallback intermediateUpdate) {
    Model *m;
    if (strcmp(token, TOKEN) != 0) return NULL;
    m = calloc(1, sizeof *m);
    m->t_end = 1e300; m->counter = 1;
    return m;
}
void fmi3FreeInstance(fmi3Instance i) { free(i); }
fmi3Status fmi3EnterInitializationMode(fmi3Instance i, fmi3Boolean tolDefined, fmi3Float64 tol,
                                       fmi3Float64 start, fmi3Boolean stopDefined, fmi3Float64 stop) {
    ((Model*)i)->time = start; return fmi3OK;
}
fmi3Status fmi3ExitInitializationMode(fmi3Instance i) { return fmi3OK; }
fmi3Status fmi3Terminate(fmi3Instance i) { return fmi3OK; }
fmi3Status fmi3GetFloat64(fmi3Instance i, const fmi3ValueReference vr[], size_t nvr, fmi3Float64 v[], size_t nv) {
    size_t k; Model *m = i;
    for (k = 0; k < nvr; k++) { if (vr[k] == 0) v[k] = m->time; else if (vr[k] == 11) v[k] = m->t_end; else return fmi3Error; }
    return fmi3OK;
}
fmi3Status fmi3SetFloat64(fmi3Instance i, const fmi3ValueReference vr[], size_t nvr, const fmi3Float64 v[], size_t nv) {
    size_t k;
    for (k = 0; k < nvr; k++) { if (vr[k] != 11) return fmi3Error; ((Model*)i)->t_end = v[k]; }
    return fmi3OK;
}
fmi3Status fmi3GetInt32(fmi3Instance i, const fmi3ValueReference vr[], size_t nvr, fmi3Int32 v[], size_t nv) {
    size_t k;
    for (k = 0; k < nvr; k++) { if (vr[k] != 2) return fmi3Error; v[k] = ((Model*)i)->counter; }
    return fmi3OK;
}
fmi3Status fmi3DoStep(fmi3Instance i, fmi3Float64 t, fmi3Float64 h, fmi3Boolean noSet,
                      fmi3Boolean *eventHandlingNeeded, fmi3Boolean *terminateSimulation,
                      fmi3Boolean *earlyReturn, fmi3Float64 *lastSuccessfulTime) {
    Model *m = i;
    double t1 = t + h;
    *eventHandlingNeeded = false; *terminateSimulation = false; *earlyReturn = false;
    if (t1 >= m->t_end - 1e-12) {
        *terminateSimulation = true;
        if (t1 > m->t_end + 1e-12) { *earlyReturn = true; t1 = m->t_end; }
    }
    while (m->counter <= t1 + 1e-12) m->counter += 1;   /* the counter steps at t = 1, 2, ... */
    m->time = t1;
    *lastSuccessfulTime = t1;
    return fmi3OK;
}
""".replace("%TOKEN%", EDGES3_TOKEN)

EDGES3_MD = f"""<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="3.0" modelName="Edges3" instantiationToken="{EDGES3_TOKEN}"
  generationTool="tests/test_fmi_edges.py">
  <CoSimulation modelIdentifier="Edges3" canHandleVariableCommunicationStepSize="true"/>
  <ModelVariables>
    <Float64 name="time" valueReference="0" causality="independent" variability="continuous"/>
    <Int32 name="counter" valueReference="2" causality="output" variability="discrete" initial="exact" start="1"/>
    <Float64 name="t_end" valueReference="11" causality="parameter" variability="fixed" start="1e300"/>
  </ModelVariables>
  <ModelStructure>
    <Output valueReference="2"/>
  </ModelStructure>
</fmiModelDescription>
"""


@pytest.fixture(scope="module")
def edges(tmp_path_factory) -> Path:
    return build_c_fmu(tmp_path_factory.mktemp("edges"), "Edges", EDGES_C, EDGES_MD, fmi=2)


@pytest.fixture(scope="module")
def edges3(tmp_path_factory) -> Path:
    return build_c_fmu(tmp_path_factory.mktemp("edges3"), "Edges3", EDGES3_C, EDGES3_MD, fmi=3)


class Rows:
    def __init__(self) -> None:
        self.rows: list[list[float]] = []

    def append(self, row) -> None:
        self.rows.append(list(row))


def fly(system: System, step: float, stop: float, tmp_path: Path) -> tuple[Master, np.ndarray]:
    """A real Master run (no network) of `system`; the recorded rows as an array."""
    rows = Rows()
    master = Master(system, MasterOptions(step=step, stop_time=stop, extract_dir=tmp_path / "x", progress=False),
                    None, rows)
    master.setup()
    try:
        master.run()
    finally:
        master.close()
    return master, np.array(rows.rows)


# -- discrete inputs of a model-exchange FMU --------------------------------------------------

def test_model_exchange_discrete_inputs_are_set_through_an_event(edges, tmp_path) -> None:
    """Before: fmi2SetInteger in continuous-time mode, refused ("can only be set in
    initialization or event mode").  Now a change of k, b or g is an event at the
    communication point; x integrates u + k + 10 b + g exactly."""
    inst = instantiate(load_model(edges, tmp_path / "x", "me"), "me")
    try:
        inst.initialize(0.0, 1.0)
        set_all = inst.value_setter(["u", "k", "b", "g"])
        read = inst.value_getter(["x"])
        h, x = 0.1, 0.0
        for n in range(10):
            u, k, b, g = 0.5, n % 3, n % 2, 0.25 * n
            set_all([u, k, b, g])
            inst.do_step(n * h, h)
            x += h * (u + k + 10 * b + g)
            assert read()[0] == pytest.approx(x, abs=1e-12)
    finally:
        inst.close()


def test_the_fixture_refuses_discrete_inputs_outside_event_mode(edges, tmp_path) -> None:
    """What makes the fixture fair: its own rule, seen through a plain fmpy call."""
    inst = instantiate(load_model(edges, tmp_path / "x", "me"), "me-raw")
    try:
        inst.initialize(0.0, 1.0)
        with pytest.raises(Exception, match="fmi2SetInteger"):
            inst._fmu.setInteger([21], [3])   # continuous-time mode: refused
    finally:
        inst.close()


# -- Integer, Boolean and String outputs ----------------------------------------------------

def test_integer_and_boolean_outputs_are_recorded_and_routed(edges, tmp_path) -> None:
    """A CS Edges' counter (Integer) and odd (Boolean) drive an ME Edges' k and b inputs;
    both are recorded as numbers.  x of the ME instance = sum over steps of h (counter + 10 odd)."""
    system = System((InstanceSpec("src", edges, {}), InstanceSpec("dst", edges, {})),
                    (Connection("src", "counter", "dst", "k"), Connection("src", "odd", "dst", "b")),
                    record=(("src", "counter"), ("src", "odd"), ("dst", "x")))
    h, stop = 0.25, 4.0
    master, rows = fly_kinds(system, {"dst": "me"}, h, stop, tmp_path)
    t, counter, odd, x = rows.T
    np.testing.assert_array_equal(counter, np.floor(t + 1e-9) + 1)      # 1, then +1 every second
    np.testing.assert_array_equal(odd, counter % 2)
    expected = np.concatenate([[0.0], np.cumsum(h * (counter[:-1] + 10 * odd[:-1]))])
    np.testing.assert_allclose(x, expected, rtol=0, atol=1e-12)


def test_string_outputs_are_read_through_the_string_getter(edges, tmp_path) -> None:
    inst = instantiate(load_model(edges, tmp_path / "x", "cs"), "strings")
    try:
        inst.initialize(0.0, 3.0)
        label, counter = inst.string_getter(["label"]), inst.value_getter(["counter"])
        seen = []
        for n in range(3):
            seen.append((label()[0], counter()[0]))
            inst.do_step(float(n), 1.0)
        assert seen == [("odd", 1.0), ("even", 2.0), ("odd", 3.0)]
        with pytest.raises(ValueError, match="'label' is String"):
            inst.value_getter(["label"])
    finally:
        inst.close()


def test_fmi3_integer_outputs_are_read_as_numbers(edges3, tmp_path) -> None:
    inst = instantiate(load_model(edges3, tmp_path / "x"), "e3")
    try:
        inst.initialize(0.0, 3.0)
        read = inst.value_getter(["counter"])
        got = []
        for n in range(6):
            got.append(read()[0])
            inst.do_step(0.5 * n, 0.5)
        assert got == [1.0, 1.0, 2.0, 2.0, 3.0, 3.0]
    finally:
        inst.close()


# -- an FMU that ends the simulation ----------------------------------------------------------

@pytest.mark.parametrize("kind", ["cs", "me"])
def test_an_fmu_ending_at_a_step_end_ends_the_run_with_that_row(kind, edges, tmp_path) -> None:
    """Stair's case: t_end = 9 s on a 0.3 s grid; the run ends with the row of t = 9 s."""
    system = System((InstanceSpec("e", edges, {"t_end": 9.0}),), record=(("e", "counter"), ("e", "x")))
    master, rows = fly_kinds(system, {"e": kind}, 0.3, 12.0, tmp_path)
    assert isinstance(master.terminated, FmuTerminated) and master.terminated.reached == pytest.approx(9.0)
    assert "ended the simulation" in master.terminated.what
    assert rows[-1, 0] == pytest.approx(9.0) and rows[-1, 1] == 10.0
    assert len(rows) == 31 and master.steps_done == 30


def test_an_fmu_ending_mid_step_keeps_the_rows_before(edges, tmp_path) -> None:
    system = System((InstanceSpec("e", edges, {"t_end": 2.05}),), record=(("e", "counter"),))
    master, rows = fly_kinds(system, {"e": "cs"}, 0.1, 5.0, tmp_path)
    assert master.terminated.reached == pytest.approx(2.05)
    assert rows[-1, 0] == pytest.approx(2.0) and len(rows) == 21 and master.steps_done == 20


def test_fmi3_terminate_simulation_ends_the_run(edges3, tmp_path) -> None:
    system = System((InstanceSpec("e3", edges3, {"t_end": 1.5}),), record=(("e3", "counter"),))
    master, rows = fly(system, 0.5, 5.0, tmp_path)
    assert master.terminated.reached == pytest.approx(1.5)
    assert list(rows[:, 0]) == [0.0, 0.5, 1.0, 1.5] and rows[-1, 1] == 2.0


# -- a time event at the rounded end of a step ------------------------------------------------

def test_a_time_event_at_a_rounded_step_end_is_handled_at_its_time(edges, tmp_path) -> None:
    """h = 0.3 s: step 9 ends at t_9 + h = 9 * 0.3 + 0.3 = 2.9999999999999996, the event is at 3 s.
    Handled there before, 4e-16 s early, which the strict fixture did not count; now at 3 s."""
    assert 9 * 0.3 + 0.3 < 3.0
    system = System((InstanceSpec("e", edges, {}),), record=(("e", "counter"), ("e", "event_time")))
    master, rows = fly_kinds(system, {"e": "me"}, 0.3, 6.0, tmp_path)
    t, counter, event_time = rows.T
    np.testing.assert_array_equal(counter, np.floor(t + 1e-9) + 1)    # no event lost or late
    np.testing.assert_array_equal(event_time[counter > 1], counter[counter > 1] - 1)   # each at its time
    assert event_time[10] == 3.0 and counter[10] == 4   # the row of t_10: handled at 3 s exactly


def fly_kinds(system: System, kinds: dict[str, str], step: float, stop: float, tmp_path: Path):
    """`fly` with some instances loaded as another kind (model exchange)."""
    models = {}
    for s in system.instances:
        kind = kinds.get(s.name, "cs")
        models[s.name] = load_model(s.fmu, tmp_path / "x", kind)

    rows = Rows()
    master = Master(system, MasterOptions(step=step, stop_time=stop, extract_dir=tmp_path / "x", progress=False),
                    None, rows, instances=lambda s: instantiate(models[s.name], s.name))
    master.setup()
    try:
        master.run()
    finally:
        master.close()
    return master, np.array(rows.rows)


@pytest.mark.slow
def test_a_vehicle_that_ends_the_simulation_ends_cpf_run_as_terminated(cpf, tmp_path) -> None:
    """The C vehicle built to end the simulation at t = 5.01 s (its battery empty, say:
    fmi2Discard with fmi2Terminated) in the mixed fleet (h = 0.02 s): the run ends as
    `terminated`, exit 0, the reason said, the rows of t <= 5 s kept."""
    from fmus.external.build_c import build_c_vehicle
    from tests.conftest import ROOT
    vehicle = build_c_vehicle(tmp_path / "fmu", "cs", end_at=5.01)
    text = (ROOT / "scenarios" / "mixed-fleet.toml").read_text()
    assert 'vehicle = "example:CVehicleCS"' in text
    scenario = tmp_path / "mixed-end.toml"
    scenario.write_text(text.replace('vehicle = "example:CVehicleCS"', f'vehicle = "{vehicle}"'))
    run = cpf("run", str(scenario), "--set", "run.stop_time=20", "--no-plots", out=tmp_path / "out")
    assert run.returncode == 0, run.stderr
    s = run.summary
    assert s["status"] == "terminated" and s["error"] is None
    assert s["terminated"]["instance"] == "auv3_vehicle" and s["terminated"]["time"] == pytest.approx(5.01)
    assert "ended the simulation" in s["terminated"]["reason"] and "terminated by FMU instance" in run.stdout
    r = run.results()
    assert len(r["time"]) == 251 and r["time"][-1] == pytest.approx(5.0) and s["steps"] == 250
