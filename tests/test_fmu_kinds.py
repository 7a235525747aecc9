"""FMI kinds in the master's FMU layer (cosim/fmi/): FMI 2.0 co-simulation and model exchange
(integrated by the instance with fixed-step RK4) and FMI 3.0 co-simulation, on FMUs that
pythonfmu did not make: the C vehicle (fmus/external/build_c.py) and two tiny C FMUs built here
with gcc against fmpy's FMI headers:

- Decay (FMI 2.0, co-simulation AND model exchange in one binary): x' = a x + u + c t, with a time
  event (x jumps by `jump` at t_event), one event indicator (x - level; `crossings` counts its
  sign changes), an initial event iteration that asks for `iterations_needed` rounds of
  fmi2NewDiscreteStates, and a derivative that silently turns NaN from t_nan on (ME).  Its CS
  side steps the exact solution.
- Decay3 (FMI 3.0 co-simulation): the same x' = a x + u + u32 stepped exactly, a Boolean input
  `frozen`, Float32 twins (output x32 = x, input u32), and an fmi3DoStep that fails with a
  logged message from t_fail on.
"""
from __future__ import annotations

import math
import shutil
from pathlib import Path

import fmpy
import numpy as np
import pytest

from cosim.fmi import FmuError, FmuInstance, IntegratorOptions, instantiate, load_model
from cosim.fmi.fmi2 import Fmi2CoSimulation, Fmi2ModelExchange
from cosim.engine.master import Master, MasterOptions
from cosim.engine.system import InstanceSpec, System
from fmus.external.build_c import build_c_vehicle
from tests.c_fmus import build_c_fmu

VEHICLE_OUTPUTS = ("pos_e", "pos_n", "pos_u", "phi_deg", "theta_deg", "psi_deg",
                   "vel_x", "vel_y", "vel_z", "rate_x", "rate_y", "rate_z")
VEHICLE_INPUTS = ("thrust", "tau_roll", "tau_pitch", "tau_yaw")

pytestmark = pytest.mark.skipif(shutil.which("gcc") is None, reason="needs gcc")


DECAY_GUID = "{5b7d0c1e-decay-4a2f-9e61-000000000002}"
DECAY_C = r"""
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "fmi2Functions.h"

#define GUID "%GUID%"
enum { VR_X = 1, VR_DERX = 2, VR_EVENTS = 4, VR_INIT_ITERS = 5, VR_CROSSINGS = 6, VR_T_CROSSING = 7,
       VR_A = 10, VR_X0, VR_T_NAN, VR_T_EVENT, VR_JUMP, VR_ITERS_NEEDED, VR_LEVEL, VR_C, VR_BOUNCE,
       VR_U = 20 };

typedef struct {
    fmi2CallbackFunctions cb;
    char name[64];
    double time, x, u, a, x0, t_nan, t_event, jump, iters_needed, level, c, bounce;
    double events, init_iters, crossings, t_crossing;
    int ct_entered, event_done, above;
} Model;

static void log_error(Model *m, const char *msg) {
    if (m->cb.logger) m->cb.logger(m->cb.componentEnvironment, m->name, fmi2Error, "logStatusError", "%s", msg);
}
static double der(const Model *m) { return m->time >= m->t_nan ? NAN : m->a * m->x + m->u + m->c * m->time; }
static double *ref(Model *m, fmi2ValueReference vr) {
    switch (vr) {
    case VR_X: return &m->x;            case VR_EVENTS: return &m->events;
    case VR_INIT_ITERS: return &m->init_iters; case VR_CROSSINGS: return &m->crossings;
    case VR_A: return &m->a;            case VR_X0: return &m->x0;
    case VR_T_NAN: return &m->t_nan;    case VR_T_EVENT: return &m->t_event;
    case VR_JUMP: return &m->jump;      case VR_ITERS_NEEDED: return &m->iters_needed;
    case VR_LEVEL: return &m->level;    case VR_U: return &m->u;
    case VR_C: return &m->c;            case VR_BOUNCE: return &m->bounce;
    case VR_T_CROSSING: return &m->t_crossing;
    default: return NULL;
    }
}
/* A crossing of x = level; with bounce > 0, falling through it resets x to level + bounce
   (ME: at the located state event; CS: at the end of the step).  1 if x was reset. */
static int count_crossing(Model *m) {
    int above = m->x > m->level;
    if (above == m->above) return 0;
    m->crossings += 1; m->above = above; m->t_crossing = m->time;
    if (above || m->bounce <= 0) return 0;
    m->x = m->level + m->bounce; m->above = 1;
    return 1;
}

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
    snprintf(m->name, sizeof m->name, "%s", instanceName);
    m->a = -1.0; m->x0 = 1.0; m->t_nan = 1e300; m->t_event = -1.0; m->jump = 1.0;
    m->iters_needed = 1.0; m->level = -1e300;
    return m;
}
void fmi2FreeInstance(fmi2Component c) { free(c); }
fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean tolDefined, fmi2Real tol, fmi2Real start,
                               fmi2Boolean stopDefined, fmi2Real stop) { ((Model*)c)->time = start; return fmi2OK; }
fmi2Status fmi2EnterInitializationMode(fmi2Component c) { return fmi2OK; }
fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    Model *m = c; m->x = m->x0; m->above = m->x > m->level; return fmi2OK;
}
fmi2Status fmi2Terminate(fmi2Component c) { return fmi2OK; }

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[]) {
    Model *m = c; size_t i;
    for (i = 0; i < nvr; i++) {
        double *p = ref(m, vr[i]);
        if (vr[i] == VR_DERX) { value[i] = der(m); continue; }
        if (!p) { log_error(m, "fmi2GetReal: unknown value reference"); return fmi2Error; }
        value[i] = *p;
    }
    return fmi2OK;
}
fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[]) {
    Model *m = c; size_t i;
    for (i = 0; i < nvr; i++) {
        double *p = ref(m, vr[i]);
        if (!p || vr[i] < VR_A) { log_error(m, "fmi2SetReal: cannot set this variable"); return fmi2Error; }
        *p = value[i];
    }
    return fmi2OK;
}

/* model exchange */
fmi2Status fmi2EnterEventMode(fmi2Component c) { return fmi2OK; }
fmi2Status fmi2NewDiscreteStates(fmi2Component c, fmi2EventInfo *e) {
    Model *m = c;
    memset(e, 0, sizeof *e);
    if (!m->ct_entered) {
        m->init_iters += 1;
        e->newDiscreteStatesNeeded = m->init_iters < m->iters_needed;
    }
    if (m->t_event >= 0 && !m->event_done && m->time >= m->t_event - 1e-12) {
        m->x += m->jump; m->events += 1; m->event_done = 1;
        e->valuesOfContinuousStatesChanged = fmi2True;
    }
    if (count_crossing(m)) e->valuesOfContinuousStatesChanged = fmi2True;
    if (m->t_event >= 0 && !m->event_done) { e->nextEventTimeDefined = fmi2True; e->nextEventTime = m->t_event; }
    return fmi2OK;
}
fmi2Status fmi2EnterContinuousTimeMode(fmi2Component c) { ((Model*)c)->ct_entered = 1; return fmi2OK; }
fmi2Status fmi2CompletedIntegratorStep(fmi2Component c, fmi2Boolean noSet, fmi2Boolean *enterEventMode,
                                       fmi2Boolean *terminateSimulation) {
    *enterEventMode = fmi2False; *terminateSimulation = fmi2False; return fmi2OK;
}
fmi2Status fmi2SetTime(fmi2Component c, fmi2Real time) { ((Model*)c)->time = time; return fmi2OK; }
fmi2Status fmi2SetContinuousStates(fmi2Component c, const fmi2Real x[], size_t nx) { ((Model*)c)->x = x[0]; return fmi2OK; }
fmi2Status fmi2GetDerivatives(fmi2Component c, fmi2Real dx[], size_t nx) { dx[0] = der(c); return fmi2OK; }
fmi2Status fmi2GetEventIndicators(fmi2Component c, fmi2Real z[], size_t nz) { Model *m = c; z[0] = m->x - m->level; return fmi2OK; }
fmi2Status fmi2GetContinuousStates(fmi2Component c, fmi2Real x[], size_t nx) { x[0] = ((Model*)c)->x; return fmi2OK; }
fmi2Status fmi2GetNominalsOfContinuousStates(fmi2Component c, fmi2Real x[], size_t nx) { x[0] = 1.0; return fmi2OK; }

/* co-simulation: the exact solution */
static double particular(const Model *m, double t) {   /* of x' = a x + u + c t, a != 0 */
    return -(m->u + m->c * t) / m->a - m->c / (m->a * m->a);
}
static void exact(Model *m, double t1) {
    double t0 = m->time, h = t1 - t0;
    if (m->a != 0) m->x = (m->x - particular(m, t0)) * exp(m->a * h) + particular(m, t1);
    else m->x += m->u * h + 0.5 * m->c * (t1 * t1 - t0 * t0);
    m->time = t1;
}
fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean noSet) {
    Model *m = c;
    m->time = t;
    if (m->t_event >= 0 && !m->event_done && m->t_event <= t + h + 1e-12) {
        exact(m, m->t_event); m->x += m->jump; m->events += 1; m->event_done = 1;
    }
    exact(m, t + h);
    count_crossing(m);
    return fmi2OK;
}
""".replace("%GUID%", DECAY_GUID)


def _decay_md() -> str:
    params = [("a", 10, -1.0), ("x0", 11, 1.0), ("t_nan", 12, 1e300), ("t_event", 13, -1.0),
              ("jump", 14, 1.0), ("iterations_needed", 15, 1.0), ("level", 16, -1e300), ("c", 17, 0.0),
              ("bounce", 18, 0.0)]
    rows = ['<ScalarVariable name="x" valueReference="1" causality="output" variability="continuous" '
            'initial="calculated"><Real/></ScalarVariable>',
            '<ScalarVariable name="der(x)" valueReference="2" causality="local" variability="continuous" '
            'initial="calculated"><Real derivative="1"/></ScalarVariable>']
    rows += [f'<ScalarVariable name="{n}" valueReference="{vr}" causality="output" variability="discrete" '
             f'initial="calculated"><Real/></ScalarVariable>'
             for n, vr in (("events", 4), ("init_iterations", 5), ("crossings", 6), ("t_crossing", 7))]
    rows += [f'<ScalarVariable name="{n}" valueReference="{vr}" causality="parameter" variability="fixed" '
             f'initial="exact"><Real start="{v!r}"/></ScalarVariable>' for n, vr, v in params]
    rows.append('<ScalarVariable name="u" valueReference="20" causality="input" variability="continuous">'
                '<Real start="0.0"/></ScalarVariable>')
    return f"""<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="Decay" guid="{DECAY_GUID}"
  generationTool="tests/test_fmu_kinds.py" numberOfEventIndicators="1">
  <ModelExchange modelIdentifier="Decay"/>
  <CoSimulation modelIdentifier="Decay" canHandleVariableCommunicationStepSize="true"/>
  <ModelVariables>
    {chr(10).join('    ' + r for r in rows)}
  </ModelVariables>
  <ModelStructure>
    <Outputs><Unknown index="1"/><Unknown index="3"/><Unknown index="4"/><Unknown index="5"/><Unknown index="6"/></Outputs>
    <Derivatives><Unknown index="2"/></Derivatives>
  </ModelStructure>
</fmiModelDescription>
"""


DECAY3_TOKEN = "{5b7d0c1e-decay-4a2f-9e61-000000000003}"
DECAY3_C = r"""
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "fmi3Functions.h"

#define TOKEN "%TOKEN%"
typedef struct {
    fmi3InstanceEnvironment env;
    fmi3LogMessageCallback log;
    double time, x, a, x0, t_fail, u;
    float u32;
    bool frozen;
} Model;

const char* fmi3GetVersion(void) { return fmi3Version; }
fmi3Status fmi3SetDebugLogging(fmi3Instance i, fmi3Boolean on, size_t n, const fmi3String cat[]) { return fmi3OK; }
fmi3Instance fmi3InstantiateCoSimulation(fmi3String instanceName, fmi3String token, fmi3String resources,
        fmi3Boolean visible, fmi3Boolean loggingOn, fmi3Boolean eventModeUsed, fmi3Boolean earlyReturnAllowed,
        const fmi3ValueReference required[], size_t nRequired, fmi3InstanceEnvironment env,
        fmi3LogMessageCallback logMessage, fmi3IntermediateUpdateCallback intermediateUpdate) {
    Model *m;
    if (strcmp(token, TOKEN) != 0) return NULL;
    m = calloc(1, sizeof *m);
    m->env = env; m->log = logMessage;
    m->a = -1.0; m->x0 = 1.0; m->t_fail = 1e300;
    return m;
}
void fmi3FreeInstance(fmi3Instance i) { free(i); }
fmi3Status fmi3EnterInitializationMode(fmi3Instance i, fmi3Boolean tolDefined, fmi3Float64 tol,
                                       fmi3Float64 start, fmi3Boolean stopDefined, fmi3Float64 stop) {
    ((Model*)i)->time = start; return fmi3OK;
}
fmi3Status fmi3ExitInitializationMode(fmi3Instance i) { Model *m = i; m->x = m->x0; return fmi3OK; }
fmi3Status fmi3Terminate(fmi3Instance i) { return fmi3OK; }

static double *ref(Model *m, fmi3ValueReference vr) {
    switch (vr) { case 0: return &m->time; case 1: return &m->x; case 10: return &m->a; case 11: return &m->x0;
                  case 12: return &m->t_fail; case 20: return &m->u; default: return NULL; }
}
fmi3Status fmi3GetFloat64(fmi3Instance i, const fmi3ValueReference vr[], size_t nvr, fmi3Float64 v[], size_t nv) {
    size_t k;
    for (k = 0; k < nvr; k++) { double *p = ref(i, vr[k]); if (!p) return fmi3Error; v[k] = *p; }
    return fmi3OK;
}
fmi3Status fmi3SetFloat64(fmi3Instance i, const fmi3ValueReference vr[], size_t nvr, const fmi3Float64 v[], size_t nv) {
    size_t k;
    for (k = 0; k < nvr; k++) { double *p = ref(i, vr[k]); if (!p || vr[k] < 10) return fmi3Error; *p = v[k]; }
    return fmi3OK;
}
fmi3Status fmi3GetFloat32(fmi3Instance i, const fmi3ValueReference vr[], size_t nvr, fmi3Float32 v[], size_t nv) {
    size_t k; Model *m = i;
    for (k = 0; k < nvr; k++) {
        if (vr[k] == 2) v[k] = (float)m->x; else if (vr[k] == 21) v[k] = m->u32; else return fmi3Error;
    }
    return fmi3OK;
}
fmi3Status fmi3SetFloat32(fmi3Instance i, const fmi3ValueReference vr[], size_t nvr, const fmi3Float32 v[], size_t nv) {
    size_t k;
    for (k = 0; k < nvr; k++) { if (vr[k] != 21) return fmi3Error; ((Model*)i)->u32 = v[k]; }
    return fmi3OK;
}
fmi3Status fmi3GetBoolean(fmi3Instance i, const fmi3ValueReference vr[], size_t nvr, fmi3Boolean v[], size_t nv) {
    size_t k;
    for (k = 0; k < nvr; k++) { if (vr[k] != 30) return fmi3Error; v[k] = ((Model*)i)->frozen; }
    return fmi3OK;
}
fmi3Status fmi3SetBoolean(fmi3Instance i, const fmi3ValueReference vr[], size_t nvr, const fmi3Boolean v[], size_t nv) {
    size_t k;
    for (k = 0; k < nvr; k++) { if (vr[k] != 30) return fmi3Error; ((Model*)i)->frozen = v[k]; }
    return fmi3OK;
}
fmi3Status fmi3DoStep(fmi3Instance i, fmi3Float64 t, fmi3Float64 h, fmi3Boolean noSet,
                      fmi3Boolean *eventHandlingNeeded, fmi3Boolean *terminateSimulation,
                      fmi3Boolean *earlyReturn, fmi3Float64 *lastSuccessfulTime) {
    Model *m = i;
    *eventHandlingNeeded = false; *terminateSimulation = false; *earlyReturn = false;
    if (t + h > m->t_fail) {
        char msg[128];
        snprintf(msg, sizeof msg, "fmi3DoStep: t_fail = %g s reached (step from %g s)", m->t_fail, t);
        if (m->log) m->log(m->env, fmi3Error, "logStatusError", msg);
        *lastSuccessfulTime = t;
        return fmi3Error;
    }
    if (!m->frozen) {
        double u = m->u + m->u32;
        if (m->a != 0) { double k = u / m->a; m->x = (m->x + k) * exp(m->a * h) - k; }
        else m->x += u * h;
    }
    m->time = t + h;
    *lastSuccessfulTime = m->time;
    return fmi3OK;
}
""".replace("%TOKEN%", DECAY3_TOKEN)

DECAY3_MD = f"""<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="3.0" modelName="Decay3" instantiationToken="{DECAY3_TOKEN}"
  generationTool="tests/test_fmu_kinds.py">
  <CoSimulation modelIdentifier="Decay3" canHandleVariableCommunicationStepSize="true"/>
  <ModelVariables>
    <Float64 name="time" valueReference="0" causality="independent" variability="continuous"/>
    <Float64 name="x" valueReference="1" causality="output" variability="continuous" initial="calculated"/>
    <Float64 name="a" valueReference="10" causality="parameter" variability="fixed" start="-1.0"/>
    <Float64 name="x0" valueReference="11" causality="parameter" variability="fixed" start="1.0"/>
    <Float64 name="t_fail" valueReference="12" causality="parameter" variability="fixed" start="1e300"/>
    <Float64 name="u" valueReference="20" causality="input" variability="continuous" start="0.0"/>
    <Float32 name="x32" valueReference="2" causality="output" variability="continuous" initial="calculated"/>
    <Float32 name="u32" valueReference="21" causality="input" variability="continuous" start="0.0"/>
    <Boolean name="frozen" valueReference="30" causality="input" variability="discrete" start="false"/>
  </ModelVariables>
  <ModelStructure>
    <Output valueReference="1"/>
    <Output valueReference="2"/>
  </ModelStructure>
</fmiModelDescription>
"""


def build_decay(out_dir: Path) -> Path:
    return build_c_fmu(out_dir, "Decay", DECAY_C, _decay_md(), fmi=2)


def build_decay3(out_dir: Path) -> Path:
    return build_c_fmu(out_dir, "Decay3", DECAY3_C, DECAY3_MD, fmi=3)


# ------------------------------------------------------------------------------------------
# fixtures and helpers
# ------------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def work(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("fmu_kinds")


@pytest.fixture(scope="module")
def vehicle_fmus(work) -> dict[str, Path]:
    return {kind: build_c_vehicle(work / "cvehicle", kind) for kind in ("cs", "me")}


@pytest.fixture(scope="module")
def decay_fmu(work) -> Path:
    return build_decay(work / "decay")


@pytest.fixture(scope="module")
def decay3_fmu(work) -> Path:
    return build_decay3(work / "decay3")


class Rows:
    """The recorder interface the master needs: append one row per communication point."""

    def __init__(self):
        self.rows: list[list[float]] = []

    def append(self, row) -> None:
        self.rows.append([float(v) for v in row])

    def array(self) -> np.ndarray:
        return np.array(self.rows)


def run_master(model, start: dict, record: tuple[str, ...], stop: float, step: float, extract: Path,
               name: str = "veh") -> tuple[Master, Rows]:
    system = System((InstanceSpec(name, model.path, start),), record=tuple((name, v) for v in record))
    rows = Rows()
    master = Master(system, MasterOptions(step=step, stop_time=stop, extract_dir=extract, progress=False),
                    None, rows, {model.path: model})
    try:
        master.setup()
        master.run()
    finally:
        master.close()
    return master, rows


def manoeuvre(t: float) -> list[float]:
    """Time-varying thrust and torques (held over each communication step)."""
    return [10.0 + 2.0 * math.sin(0.3 * t), 0.02 * math.sin(0.7 * t), 0.3 * math.sin(0.2 * t),
            0.4 * math.cos(0.15 * t)]


def run_instance(model, name: str, stop: float, h: float, options: IntegratorOptions | None = None,
                 start: dict | None = None) -> np.ndarray:
    inst = instantiate(model, name, options)
    try:
        inst.set_start(start or {})
        inst.initialize(0.0, stop)
        get, set_ = inst.real_getter(VEHICLE_OUTPUTS), inst.real_setter(VEHICLE_INPUTS)
        out = []
        n = int(round(stop / h))
        for k in range(n + 1):
            out.append(list(get()))
            if k < n:
                set_(manoeuvre(k * h))
                inst.do_step(k * h, h)
        return np.array(out)
    finally:
        inst.close()


# ------------------------------------------------------------------------------------------
# the C vehicle as co-simulation and as model exchange
# ------------------------------------------------------------------------------------------

# Both builds integrate the same equations with classical RK4 on the same sub-steps (CS:
# internal_step 0.01 s inside fmi2DoStep; ME: the master's IntegratorOptions default 0.01 s),
# with inputs held over the communication step; what differs is the CS build's quaternion
# renormalisation after every sub-step and the order of floating-point operations.  Measured
# over 60 s of this 3-D manoeuvre: max difference 1.4e-12.  1e-9 is below what a slip shows:
# ME at 0.005 s instead of 0.01 s differs by 1.1e-8, at 0.02 s by 1.5e-7 (fourth order), an
# input not held over the step far more.  (A stage at the wrong time does not show on this
# autonomous model: the Decay test with a time-dependent right-hand side checks that.)
SAME_STEP_TOL = 1e-9


def test_c_vehicle_cs_and_me_agree_through_fmu_instance(vehicle_fmus, work):
    cs = load_model(vehicle_fmus["cs"], work / "x")
    me = load_model(vehicle_fmus["me"], work / "x")
    assert (cs.kind, cs.kinds, cs.label) == ("cs", ("cs",), "FMI 2.0 co-simulation")
    assert (me.kind, me.kinds, me.label) == ("me", ("me",), "FMI 2.0 model exchange")
    assert len(me.states) == 13 and me.states[0] == "pos_e"
    a = run_instance(cs, "veh_cs", 60.0, 0.1)
    b = run_instance(me, "veh_me", 60.0, 0.1)
    assert np.abs(a[-1, :3]).max() > 50          # it went somewhere: a real manoeuvre
    assert np.abs(a - b).max() < SAME_STEP_TOL, np.abs(a - b).max(axis=0)

    # The ME sub-step matters and is the one asked for: 0.02 s is measurably different (so the
    # comparison above can fail), yet fourth order close.
    coarse = run_instance(me, "veh_me2", 60.0, 0.1, IntegratorOptions(internal_step=0.02))
    diff = np.abs(coarse - a).max()
    assert 5e-8 < diff < 1e-4, diff
    # ... and a start value `internal_step` (a CS parameter of this vehicle, not an ME variable)
    # sets it for the ME build too, so one scenario fits both builds.
    via_start = run_instance(me, "veh_me3", 60.0, 0.1, start={"internal_step": 0.02})
    assert np.array_equal(via_start, coarse)
    cs_coarse = run_instance(cs, "veh_cs2", 60.0, 0.1, start={"internal_step": 0.02})
    assert np.abs(cs_coarse - coarse).max() < SAME_STEP_TOL


def test_c_vehicle_through_the_master_cs_and_me_agree(vehicle_fmus, work):
    """A System of one instance, constant inputs as start values, 30 s at h = 0.1 s."""
    start = {"thrust": 8.0, "tau_roll": 0.01, "tau_pitch": -0.2, "tau_yaw": 0.3, "psi0_deg": 30.0}
    results = {}
    for kind in ("cs", "me"):
        model = load_model(vehicle_fmus[kind], work / "x")
        master, rows = run_master(model, start, VEHICLE_OUTPUTS, 30.0, 0.1, work / "x")
        assert master.steps_done == 300
        results[kind] = rows.array()
    cs, me = results["cs"], results["me"]
    assert cs.shape == me.shape == (301, 1 + len(VEHICLE_OUTPUTS))
    assert np.array_equal(cs[:, 0], np.arange(301) * 0.1)
    assert np.abs(cs[-1, 1:4]).max() > 20
    assert np.abs(cs - me).max() < SAME_STEP_TOL


def test_c_vehicle_me_error_names_instance_time_and_fmu_message(vehicle_fmus, work):
    """The C vehicle itself returns fmi2Error for a non-finite derivative: the run stops at that
    step with the instance name, the communication time and the FMU's own message."""
    model = load_model(vehicle_fmus["me"], work / "x")
    inst = instantiate(model, "ext_auv")
    try:
        inst.initialize(0.0, 10.0)
        set_ = inst.real_setter(["thrust"])
        with pytest.raises(FmuError) as err:
            for k in range(100):
                set_([float("nan") if k == 7 else 5.0])
                inst.do_step(k * 0.1, 0.1)
        text = str(err.value)
        assert err.value.instance == "ext_auv" and err.value.time == pytest.approx(0.7)
        assert "FMU instance 'ext_auv' at t = 0.7 s" in text
        assert "fmi2GetDerivatives at t = 0.7 s" in text and "returned ERROR" in text
        assert "thrust" in text and "non-finite" in text          # the FMU's log message
    finally:
        inst.close()


# ------------------------------------------------------------------------------------------
# model exchange in detail: events, initial event iteration, NaN
# ------------------------------------------------------------------------------------------

def _decay_exact(t: np.ndarray, x0: float, a: float, t_event: float, jump: float) -> np.ndarray:
    x_ev = x0 * math.exp(a * t_event) + jump
    return np.where(t < t_event, x0 * np.exp(a * t), x_ev * np.exp(a * (t - t_event)))


def test_both_kinds_prefer_co_simulation_unless_asked(decay_fmu, work):
    cs = load_model(decay_fmu, work / "x")
    me = load_model(decay_fmu, work / "x", kind="me")
    assert cs.kinds == me.kinds == ("cs", "me")
    assert (cs.kind, me.kind) == ("cs", "me")
    assert me.states == ("x",) and me.n_event_indicators == 1 and cs.n_event_indicators == 0
    a, b = instantiate(cs, "a"), instantiate(me, "b")
    try:
        assert type(a) is Fmi2CoSimulation and type(b) is Fmi2ModelExchange
        assert isinstance(a, FmuInstance) and isinstance(b, FmuInstance)   # the master's protocol
    finally:
        a.close()
        b.close()


@pytest.mark.parametrize("kind", ["cs", "me"])
def test_decay_time_event_state_event_and_initial_iteration(decay_fmu, work, kind):
    """x' = -x, x(0) = 1, x jumps by +1 at t = 0.555 s (between sub-steps), crosses 0.5 once.
    ME: RK4 at 0.01 s hits the time event exactly, so x follows the exact solution to ~1e-10;
    handling the event at the end of its sub-step (0.56 s) would be off by ~5e-3."""
    model = load_model(decay_fmu, work / "x", kind=kind)
    start = {"t_event": 0.555, "jump": 1.0, "level": 0.5, "iterations_needed": 3.0}
    master, rows = run_master(model, start, ("x", "events", "crossings", "init_iterations"), 3.0, 0.1,
                              work / "x", name="decay")
    r = rows.array()
    t, x = r[:, 0], r[:, 1]
    assert np.abs(x - _decay_exact(t, 1.0, -1.0, 0.555, 1.0)).max() < (1e-9 if kind == "me" else 1e-13)
    assert r[-1, 2] == 1.0                               # one time event
    # crossing of x = 0.5 at t = 0.555 + ln(1.574.../0.5) = 1.70 s
    assert r[-1, 3] == 1.0 and r[np.searchsorted(t, 1.65), 3] == 0.0
    if kind == "me":
        assert r[0, 4] == 3.0                            # fmi2NewDiscreteStates until done


@pytest.mark.parametrize(("solver", "tol"), [("rk4", 1e-9), ("dopri5", 1e-8)])
def test_me_state_events_are_located(decay_fmu, work, solver, tol):
    """x' = -x from 1; each time x falls through 0.5 it is reset to 1 (a state event with a
    state reset), so the crossings are at k ln 2 = 0.693, 1.386, 2.079, 2.773 s, between
    sub-steps and communication points.  Located by bisection, each crossing time and the
    sawtooth x(t) = exp(-(t - k ln 2)) are exact to `tol`; handling the event at the end of
    its 0.01 s sub-step instead would be off by up to 1e-2 s and 1e-2 in x."""
    model = load_model(decay_fmu, work / "x", kind="me")
    start = {"level": 0.5, "bounce": 0.5, "internal_step": 0.01, "solver": solver,
             "rtol": 1e-10, "atol": 1e-12}
    _, rows = run_master(model, start, ("x", "crossings", "t_crossing"), 3.0, 0.1, work / "x", name="saw")
    r = rows.array()
    t, x, crossings, t_crossing = r.T
    k = np.floor(t / math.log(2.0) + 1e-12)
    assert np.array_equal(crossings, k) and crossings[-1] == 4
    assert np.abs(t_crossing - k * math.log(2.0)).max() < tol
    assert np.abs(x - np.exp(-(t - k * math.log(2.0)))).max() < tol


def test_state_event_tolerance_is_checked():
    with pytest.raises(ValueError, match="event_tolerance"):
        IntegratorOptions(event_tolerance=0.0)


def test_decay_time_dependent_rhs_me_against_exact_cs(decay_fmu, work):
    """x' = -x + 0.3 + 2 t: the right-hand side depends on time, so every RK4 stage must be at
    its own time (a stage at the wrong time is off by ~1e-3); CS steps the exact solution."""
    start = {"u": 0.3, "c": 2.0, "a": -1.0, "x0": 1.0}
    out = {}
    for kind in ("cs", "me"):
        model = load_model(decay_fmu, work / "x", kind=kind)
        _, rows = run_master(model, start, ("x",), 5.0, 0.1, work / "x", name=f"decay_{kind}")
        out[kind] = rows.array()
    t = out["cs"][:, 0]
    x_p = 0.3 + 2.0 * t - 2.0                                  # u + c t - c for a = -1
    exact = (1.0 - (0.3 - 2.0)) * np.exp(-t) + x_p
    assert np.abs(out["cs"][:, 1] - exact).max() < 1e-12
    assert np.abs(out["me"][:, 1] - exact).max() < 1e-9


def test_me_nan_stops_the_run_at_that_step_with_name_time_message(decay_fmu, work):
    """The derivative turns NaN (silently, status OK) from t = 0.537 s: the master's RK4 finds
    the non-finite state in the sub-step [0.53, 0.54] of the step from t = 0.5 s."""
    model = load_model(decay_fmu, work / "x", kind="me")
    system = System((InstanceSpec("decay", model.path, {"t_nan": 0.537}),), record=(("decay", "x"),))
    rows = Rows()
    master = Master(system, MasterOptions(step=0.1, stop_time=2.0, extract_dir=work / "x", progress=False),
                    None, rows, {model.path: model})
    try:
        master.setup()
        with pytest.raises(FmuError) as err:
            master.run()
    finally:
        master.close()
    text = str(err.value)
    assert err.value.instance == "decay" and err.value.time == pytest.approx(0.5)
    assert text.startswith("FMU instance 'decay' at t = 0.5 s: state is not finite")
    assert "from t = 0.53 s to 0.54 s: x = nan" in text
    assert master.steps_done == 5 and len(rows.rows) == 6      # rows for t = 0 ... 0.5 kept
    assert np.isfinite(rows.array()).all()


def test_internal_step_options_are_checked():
    with pytest.raises(ValueError, match="internal_step"):
        IntegratorOptions(internal_step=0.0)
    with pytest.raises(ValueError, match="internal_step"):
        IntegratorOptions(internal_step=float("nan"))


# ------------------------------------------------------------------------------------------
# FMI 3.0 co-simulation
# ------------------------------------------------------------------------------------------

def test_fmi3_co_simulation_runs_through_the_master(decay3_fmu, work):
    model = load_model(decay3_fmu, work / "x")
    assert model.label == "FMI 3.0 co-simulation" and model.platforms == (fmpy.platform_tuple,)
    assert model.variables["x"].type == "Float64"
    master, rows = run_master(model, {"a": -0.5, "x0": 2.0, "u": 0.25}, ("x",), 4.0, 0.1, work / "x", "d3")
    r = rows.array()
    exact = (2.0 - 0.5) * np.exp(-0.5 * r[:, 0]) + 0.5           # x' = -0.5 x + 0.25
    assert master.steps_done == 40 and np.abs(r[:, 1] - exact).max() < 1e-12


def test_fmi3_float32_variables_mixed_with_float64(decay3_fmu, work):
    """Float32 inputs and outputs go through the same getters and setters as Float64 ones, each
    type in its own fmi3Get/SetFloat32|64 call, in the order asked for."""
    model = load_model(decay3_fmu, work / "x")
    inst = instantiate(model, "d3f")
    try:
        inst.initialize(0.0, 2.0)
        get, set_inputs = inst.real_getter(["x32", "x", "u32"]), inst.real_setter(["u32", "u"])
        set_inputs([0.25, 0.5])                                   # x' = -x + 0.75
        assert list(get())[2] == 0.25
        inst.do_step(0.0, 0.5)
        x32, x, _ = get()
        exact = (1.0 - 0.75) * math.exp(-0.5) + 0.75
        assert x == pytest.approx(exact, abs=1e-14)
        assert x32 == float(np.float32(x)) and x32 != x          # the output's own precision
    finally:
        inst.close()


def test_fmi3_boolean_input_and_error_with_fmu_message(decay3_fmu, work):
    model = load_model(decay3_fmu, work / "x")
    inst = instantiate(model, "d3")
    try:
        inst.set_start({"t_fail": 0.75})
        inst.initialize(0.0, 2.0)
        get, freeze = inst.real_getter(["x"]), inst.boolean_setter(["frozen"])
        inst.do_step(0.0, 0.1)
        x1 = get()[0]
        assert x1 == pytest.approx(math.exp(-0.1), abs=1e-14)
        freeze([True])
        inst.do_step(0.1, 0.1)
        assert get()[0] == x1                                     # frozen: no change
        freeze([False])
        with pytest.raises(FmuError) as err:
            for k in range(2, 20):
                inst.do_step(k * 0.1, 0.1)
        text = str(err.value)
        assert "FMU instance 'd3' at t = 0.7 s: fmi3DoStep from t = 0.7 s returned ERROR" in text
        assert "t_fail = 0.75 s reached" in text                  # through the FMI 3 log callback
    finally:
        inst.close()


def test_wrong_or_unsupported_kind_is_an_error_naming_the_file(vehicle_fmus, decay3_fmu, work):
    with pytest.raises(ValueError) as err:
        load_model(vehicle_fmus["me"], work / "x", kind="cs")
    assert str(vehicle_fmus["me"]) in str(err.value)
    assert "asked for co-simulation" in str(err.value) and "only model exchange" in str(err.value)
    with pytest.raises(ValueError, match="asked for model exchange.*only co-simulation"):
        load_model(decay3_fmu, work / "x", kind="me")
    with pytest.raises(ValueError, match="kind must be"):
        load_model(decay3_fmu, work / "x", kind="both")
