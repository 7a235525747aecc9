"""FMI 2.0 instances through fmpy: co-simulation (fmi2DoStep integrates) and model exchange
(the instance is an `OdeSystem` the integrators of cosim.fmi.integrators step).

Values go through raw ctypes functions with preallocated buffers, one call per batch; the
status is checked here, and errors carry the instance name, the time and the FMU's log.
"""
from __future__ import annotations

import ctypes
import math
from dataclasses import replace
from typing import Callable, Mapping, Sequence

import numpy as np
from ctypes import c_double
from fmpy.fmi2 import FMU2Model, FMU2Slave

from .instance import FmuError, FmuTerminated, InstanceBase
from .integrators import INTEGRATOR_KEYS, IntegrationError, IntegratorOptions, make_integrator
from .loading import ModelInfo
from .log import LOG, status_name


def _to_int(value: float) -> int:
    return int(round(value))


class Fmi2Instance(InstanceBase):
    """What FMI 2.0 co-simulation and model exchange share: values, start, initialisation."""
    _fmu_class: type = FMU2Slave
    _TYPED = {"Integer": ("getInteger", "setInteger", _to_int), "Enumeration": ("getInteger", "setInteger", _to_int),
              "Boolean": ("getBoolean", "setBoolean", bool)}

    def __init__(self, model: ModelInfo, name: str, options: IntegratorOptions | None = None):
        super().__init__(model, name, options)
        self._fmu = self._call("loading the FMU's shared library", lambda: self._fmu_class(
            guid=model.guid, unzipDirectory=str(model.unzip_dir), modelIdentifier=model.model_identifier,
            instanceName=name))
        self._call("instantiate", lambda: self._fmu.instantiate(callbacks=LOG.callbacks, loggingOn=True))

    def set_start(self, values: Mapping[str, object]) -> None:
        """Set start values of parameters and inputs, grouped by type."""
        fmu = self._fmu
        setters = {"Real": fmu.setReal, "Integer": fmu.setInteger, "Boolean": fmu.setBoolean,
                   "String": fmu.setString}
        for type_, (refs, vals) in self._group_start(values).items():
            if type_ == "Real":
                vals = [float(v) for v in vals]
            elif type_ in ("Integer", "Enumeration"):
                type_, vals = "Integer", [int(v) for v in vals]
            elif type_ == "Boolean":
                vals = [bool(v) for v in vals]
            self._call(f"setting {type_} start values", lambda: setters[type_](refs, vals))

    def _enter_initialization(self, start_time: float, stop_time: float) -> None:
        self._time = start_time
        self._call("setupExperiment", lambda: self._fmu.setupExperiment(startTime=start_time, stopTime=stop_time))
        self._call("enterInitializationMode", self._fmu.enterInitializationMode)
        self._call("exitInitializationMode", self._fmu.exitInitializationMode)

    def _bare(self, fname: str):
        """The hot path's call: `fname` without fmpy's argtypes (converting every argument costs
        as much as the call), so callers pass ctypes objects only; and the component as one."""
        fn = self._fmu.dll[fname]   # a new function object: fmpy's own keeps its argtypes
        fn.restype = ctypes.c_int
        return fn, ctypes.c_void_p(self._fmu.component)

    def real_getter(self, names: Sequence[str]) -> Callable[[], ctypes.Array]:
        """A function returning the current values of `names` (one fmi2GetReal call)."""
        refs = self._refs(names, ("Real",), "real getter")
        vr = (ctypes.c_uint * len(refs))(*refs)
        out = (ctypes.c_double * len(refs))()
        (get, comp), n, check = self._bare("fmi2GetReal"), ctypes.c_size_t(len(refs)), self._check

        def read() -> ctypes.Array:
            status = get(comp, vr, n, out)
            if status:
                check(status, "fmi2GetReal")
            return out
        return read

    def real_setter(self, names: Sequence[str]) -> Callable[[Sequence[float]], None]:
        refs = self._refs(names, ("Real",), "real setter")
        vr = (ctypes.c_uint * len(refs))(*refs)
        buf = (ctypes.c_double * len(refs))()
        (set_, comp), n, check = self._bare("fmi2SetReal"), ctypes.c_size_t(len(refs)), self._check

        def write(values: Sequence[float]) -> None:
            buf[:] = values
            status = set_(comp, vr, n, buf)
            if status:
                check(status, "fmi2SetReal")
        return write

    def boolean_setter(self, names: Sequence[str]) -> Callable[[Sequence[bool]], None]:
        refs = self._refs(names, ("Boolean",), "boolean setter")
        vr = (ctypes.c_uint * len(refs))(*refs)
        buf = (ctypes.c_int * len(refs))()
        (set_, comp), n, check = self._bare("fmi2SetBoolean"), ctypes.c_size_t(len(refs)), self._check

        def write(values: Sequence[bool]) -> None:
            buf[:] = [1 if v else 0 for v in values]
            status = set_(comp, vr, n, buf)
            if status:
                check(status, "fmi2SetBoolean")
        return write


class Fmi2CoSimulation(Fmi2Instance):
    """An FMI 2.0 co-simulation slave: doStep does the integration."""
    _fmu_class = FMU2Slave

    def __init__(self, model: ModelInfo, name: str, options: IntegratorOptions | None = None):
        super().__init__(model, name, options)
        self._do_step = None

    def initialize(self, start_time: float, stop_time: float) -> None:
        self._enter_initialization(start_time, stop_time)

    def do_step(self, time: float, step: float) -> None:
        self._time = time
        if self._do_step is None:
            self._do_step = self._bare("fmi2DoStep")
        fn, comp = self._do_step
        status = fn(comp, c_double(time), c_double(step), 1)
        if status > 1:
            if status == 2:   # fmi2Discard: maybe the FMU asks to end the simulation
                self._terminated(time, step)
            raise FmuError(self.name, time, f"doStep from t = {time:.6g} s returned {status_name(status)}")

    def _terminated(self, time: float, step: float) -> None:
        """Raise FmuTerminated when a discarded step is the FMU's request to end (fmi2Terminated),
        with the last successful time it reports (the step's end when it reports none)."""
        from fmpy.fmi2 import fmi2LastSuccessfulTime, fmi2Terminated
        # pythonfmu 0.7.0 reports every doStep that returned False as a wish to terminate,
        # a failure it logged as an error too: an error in the log makes it a failure.
        if any(p.startswith(("[ERROR]", "[FATAL]")) for p in LOG.problems(self.name)):
            return
        try:
            if not self._fmu.getBooleanStatus(fmi2Terminated):
                return
        except Exception:   # an FMU without the status functions: an ordinary discard
            return
        try:
            reached = float(self._fmu.getRealStatus(fmi2LastSuccessfulTime))
        except Exception:
            reached = time + step
        raise FmuTerminated(self.name, time, f"the FMU ended the simulation at t = {reached:.9g} s "
                            f"(fmi2DoStep from t = {time:.6g} s: fmi2Discard, fmi2Terminated)", reached)


# Start-value names of the integrator settings -> IntegratorOptions fields.
_OPTION_FIELDS = {"internal_step": "internal_step", "solver": "method", "rtol": "rtol", "atol": "atol",
                  "event_tolerance": "event_tolerance"}


class Fmi2ModelExchange(Fmi2Instance):
    """An FMI 2.0 model-exchange FMU integrated here, over each communication step, by the
    integrator its options name (cosim.fmi.integrators); this class is its OdeSystem."""
    _fmu_class = FMU2Model

    def __init__(self, model: ModelInfo, name: str, options: IntegratorOptions | None = None):
        super().__init__(model, name, options)
        nx, nz = len(model.states), model.n_event_indicators
        self._nx, self._nz = nx, nz
        # ctypes buffers for the FMU, numpy views of them for copying to and from the integrator
        self._x_c, self._dx_c, self._z_c = (ctypes.c_double * nx)(), (ctypes.c_double * nx)(), (ctypes.c_double * nz)()
        self._xv, self._dxv = (np.ctypeslib.as_array(b) if nx else np.zeros(0) for b in (self._x_c, self._dx_c))
        self._zv = np.ctypeslib.as_array(self._z_c) if nz else np.zeros(0)
        self._enter_event = ctypes.c_int(0)
        self._terminate = ctypes.c_int(0)
        self._event_time = 0.0   # where the current event iteration is (a termination's time)
        self._fns = None
        self._solver = None

    # -- the FMU's side -------------------------------------------------------------------
    def set_start(self, values: Mapping[str, object]) -> None:
        """Integrator settings ride along as start values the FMU does not have itself:
        internal_step, solver ("rk4" | "dopri5"), rtol, atol, event_tolerance (INTEGRATOR_KEYS)."""
        given = {k: values[k] for k in INTEGRATOR_KEYS if k in values and k not in self.model.variables}
        if given:
            values = {k: v for k, v in values.items() if k not in given}
            try:
                self.options = replace(self.options, **{_OPTION_FIELDS[k]: (v if k == "solver" else float(v))
                                                       for k, v in given.items()})
            except (TypeError, ValueError) as exc:
                raise ValueError(f"FMU instance '{self.name}' ({self.model.path.name}): {exc}") from None
        super().set_start(values)

    # -- inputs: discrete ones change only at an event ------------------------------------
    def value_setter(self, names: Sequence[str]) -> Callable[[Sequence[float]], None]:
        return self._event_setter(names, super().value_setter)

    def real_setter(self, names: Sequence[str]) -> Callable[[Sequence[float]], None]:
        return self._event_setter(names, super().real_setter)

    def _plain_real_setter(self, names: Sequence[str]) -> Callable[[Sequence[float]], None]:
        return Fmi2Instance.real_setter(self, names)

    def boolean_setter(self, names: Sequence[str]) -> Callable[[Sequence[bool]], None]:
        return self._event_setter(names, super().boolean_setter)

    def _event_setter(self, names: Sequence[str], make: Callable) -> Callable[[Sequence], None]:
        """FMI 2.0 model exchange takes discrete inputs (Integer, Boolean, discrete Real) only in
        initialization or event mode: set after initialisation, a change of one is an event
        at the current time (enter event mode, set, iterate, back to continuous time); the
        continuous inputs are set as they are.  Unchanged discrete values are not set again."""
        names = list(names)
        discrete = [i for i, n in enumerate(names) if self._is_discrete(n)]
        if not discrete:
            return make(names)
        continuous = [i for i in range(len(names)) if i not in discrete]
        set_discrete = make([names[i] for i in discrete])
        set_continuous = make([names[i] for i in continuous]) if continuous else None
        last: list = [None]

        def write(values: Sequence) -> None:
            if set_continuous is not None:
                set_continuous([values[i] for i in continuous])
            now = [values[i] for i in discrete]
            if now == last[0]:
                return
            if self._solver is None:   # before the first step: still initialisation's values
                set_discrete(now)
            else:
                self._input_event(lambda: set_discrete(now))
            last[0] = now
        return write

    def _is_discrete(self, name: str) -> bool:
        var = self.variable(name)
        return var.type != "Real" or var.variability in ("discrete", "fixed", "tunable", "constant")

    def _input_event(self, set_inputs: Callable[[], None]) -> None:
        """An event at the current time for changed discrete inputs; the integrator restarts
        from the states and indicators after it."""
        t = self._solver.t_system if math.isfinite(self._solver.t_system) else (self._time or 0.0)
        self._event_time = t
        self._call("fmi2EnterEventMode", self._fmu.enterEventMode)
        set_inputs()
        next_event = self._event_iteration(f"the input change at t = {t:.9g} s")
        self._read_after_event()
        self._solver.start(self._xv, self._zv, next_event)

    def initialize(self, start_time: float, stop_time: float) -> None:
        self._enter_initialization(start_time, stop_time)
        self._event_time = start_time
        f = self._fmu._functions
        self._fns = (f["fmi2SetTime"], f["fmi2SetContinuousStates"], f["fmi2GetDerivatives"],
                     f["fmi2CompletedIntegratorStep"], f["fmi2GetEventIndicators"], self._fmu.component)
        next_event = self._event_iteration("initialisation")
        self._read_after_event()
        self._solver = make_integrator(self, self.options)
        self._solver.start(self._xv, self._zv, next_event)

    def do_step(self, time: float, step: float) -> None:
        """Integrate from `time` to `time + step` (errors carry `time`, the communication point,
        and say which sub-step or stage failed)."""
        self._time = time
        try:
            self._solver.advance(time, step)
        except IntegrationError as exc:
            raise self._fail(str(exc)) from None

    def _event_iteration(self, where: str) -> float:
        """fmi2NewDiscreteStates until no new discrete states are needed, then continuous-time
        mode; returns the next time event (inf: none)."""
        for _ in range(self.options.max_event_iterations):
            need, terminate, _, _, next_defined, next_time = self._call(
                "fmi2NewDiscreteStates", self._fmu.newDiscreteStates)
            if terminate:
                raise FmuTerminated(self.name, self._time, f"the FMU ended the simulation in the event "
                                    f"iteration at {where} (terminateSimulation)", self._event_time)
            if not need:
                break
        else:
            raise self._fail(f"event iteration at {where} did not converge in "
                             f"{self.options.max_event_iterations} fmi2NewDiscreteStates calls")
        self._call("fmi2EnterContinuousTimeMode", self._fmu.enterContinuousTimeMode)
        return next_time if next_defined else math.inf

    def _read_after_event(self) -> None:
        """Read the (possibly re-initialised) states and the event indicators."""
        fmu = self._fmu
        if self._nx:
            self._call("fmi2GetContinuousStates", lambda: fmu.getContinuousStates(self._x_c, self._nx))
        if self._nz:
            self._call("fmi2GetEventIndicators", lambda: fmu.getEventIndicators(self._z_c, self._nz))

    # -- OdeSystem: what the integrator sees ----------------------------------------------
    @property
    def state_names(self) -> Sequence[str]:
        return self.model.states

    @property
    def n_indicators(self) -> int:
        return self._nz

    def set_point(self, t: float, x: np.ndarray) -> None:
        set_time, set_x, _, _, _, comp = self._fns
        status = set_time(comp, t)
        if status:
            self._check(status, f"fmi2SetTime({t:.9g})")
        if self._nx:
            self._xv[:] = x
            status = set_x(comp, self._x_c, self._nx)
            if status:
                self._check(status, f"fmi2SetContinuousStates at t = {t:.9g} s")

    def derivatives(self, t: float, out: np.ndarray) -> None:
        if not self._nx:
            return
        get_der, comp = self._fns[2], self._fns[5]
        status = get_der(comp, self._dx_c, self._nx)
        if status:
            self._check(status, f"fmi2GetDerivatives at t = {t:.9g} s")
        out[:] = self._dxv

    def indicators(self, t: float, out: np.ndarray) -> None:
        get_z, comp = self._fns[4:]
        status = get_z(comp, self._z_c, self._nz)
        if status:
            self._check(status, f"fmi2GetEventIndicators at t = {t:.9g} s")
        out[:] = self._zv

    def completed_step(self, t: float) -> bool:
        completed, comp = self._fns[3], self._fns[5]
        status = completed(comp, 1, ctypes.byref(self._enter_event), ctypes.byref(self._terminate))
        if status:
            self._check(status, f"fmi2CompletedIntegratorStep at t = {t:.9g} s")
        if self._terminate.value:
            raise FmuTerminated(self.name, self._time, f"the FMU ended the simulation at t = {t:.9g} s "
                                f"(fmi2CompletedIntegratorStep: terminateSimulation)", t)
        return bool(self._enter_event.value)

    def event(self, t: float, why: str, x: np.ndarray, z: np.ndarray) -> float:
        self._event_time = t
        self._call("fmi2EnterEventMode", self._fmu.enterEventMode)
        next_event = self._event_iteration(f"the {why} at t = {t:.9g} s")
        self._read_after_event()
        x[:] = self._xv
        z[:] = self._zv
        return next_event
