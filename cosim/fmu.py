"""A narrow layer over fmpy: FMI 2.0 co-simulation and model exchange, FMI 3.0 co-simulation.

Below: fmpy's FMU2Slave / FMU2Model / FMU3Slave (raw FMI calls).  Here: a typed record of
the model description (`read_fmu`, no extraction; `load_model`, checked and extracted once,
keyed by content hash, so numba's compiled cache inside a pythonfmu FMU survives between
runs), a logger that keeps each instance's recent messages, batched getters/setters with
preallocated ctypes buffers, and errors that name the file, or the instance, the simulation
time and the FMU's own log.

Every kind has the same surface (`FmuInstance(model, name)`: set_start, initialize,
real_getter, real_setter, boolean_setter, do_step, close), so the master does not know which
kind it drives.  A model-exchange FMU is integrated by the instance itself over each
communication step: fixed-step classical RK4, n = ceil(h / internal_step) equal sub-steps
landing on t + h, inputs held over the step, time and continuous states set for every stage,
fmi2CompletedIntegratorStep after every accepted sub-step.  Events: time events split the step
and are hit exactly; step events (completedIntegratorStep) run the event iteration at the end
of their sub-step; state events (a sign change of an event indicator over a sub-step) are
located by bisection on RK4 steps from the sub-step's start to within `event_tolerance` s,
and the event iteration runs just after the crossing; integration then goes on from there.
A non-finite state stops the run with the instance name, the time and the states that went bad.

Kind choice: an FMU that has both kinds runs as co-simulation unless `load_model(..., kind=
"me")` asks otherwise; a forced kind the FMU lacks is an error that names the file.
"""
from __future__ import annotations

import ctypes
import difflib
import hashlib
import math
import shutil
import tempfile
import zipfile
from collections import deque
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Callable, Collection, Mapping, Sequence

import numpy as np

import fmpy
from fmpy import read_model_description
from fmpy.fmi2 import (FMU2Model, FMU2Slave, defaultCallbacks, fmi2CallbackFunctions,
                       fmi2CallbackLoggerTYPE)

_STATUS = ("OK", "WARNING", "DISCARD", "ERROR", "FATAL", "PENDING")

KIND_NAMES = {"cs": "co-simulation", "me": "model exchange"}
# (FMI major version, kind) pairs this layer can drive.
SUPPORTED = {(2, "cs"), (2, "me"), (3, "cs")}
# Start-value name that sets the RK4 sub-step of a model-exchange instance (when the FMU has
# no variable of that name), so a scenario reads the same for the CS and ME build of a model.
INTERNAL_STEP = "internal_step"
# Start values a model-exchange instance takes as integrator settings (not FMU variables).
INTEGRATOR_KEYS = (INTERNAL_STEP, "solver", "rtol", "atol", "event_tolerance")


def kind_label(kind: str) -> str:
    return KIND_NAMES.get(kind, kind)


class FmuError(RuntimeError):
    """An FMU failed: carries the instance name, simulation time and the FMU's log."""

    def __init__(self, instance: str, time: float | None, what: str, log: Sequence[str] = ()):
        self.instance, self.time, self.what, self.log = instance, time, what, tuple(log)
        at = f" at t = {time:.6g} s" if time is not None else ""
        detail = ("\n  FMU log:\n    " + "\n    ".join(self.log)) if self.log else ""
        super().__init__(f"FMU instance '{instance}'{at}: {what}{detail}")


@dataclass(frozen=True)
class Variable:
    name: str
    value_reference: int
    type: str           # FMI 2: Real | Integer | Boolean | String | Enumeration; FMI 3: Float64 ...
    causality: str
    variability: str
    start: object
    description: str


def _platform_for(fmi_major: int) -> str:
    """The binaries/ folder name of this machine for an FMI version (linux64, x86_64-linux)."""
    return fmpy.platform_tuple if fmi_major >= 3 else fmpy.platform


@dataclass(frozen=True)
class FmuDescription:
    """What an FMU file declares, read without extracting or loading anything."""
    path: Path
    fmi_version: str
    model_name: str
    guid: str
    identifiers: Mapping[str, str]          # kind ("cs" | "me") -> model identifier
    variables: Mapping[str, Variable]
    platforms: tuple[str, ...]              # folders under binaries/ that hold files
    files: frozenset[str]
    has_sources: bool
    states: tuple[str, ...]                 # continuous states (ME), in state-vector order
    n_event_indicators: int
    generation_tool: str
    # output -> the inputs it depends on at the same instant, where ModelStructure declares it
    direct_inputs: Mapping[str, tuple[str, ...]] = field(default_factory=dict)

    @property
    def fmi_major(self) -> int:
        return int(self.fmi_version.split(".")[0])

    @property
    def kinds(self) -> tuple[str, ...]:
        return tuple(k for k in ("cs", "me") if k in self.identifiers)

    @property
    def kinds_label(self) -> str:
        return " and ".join(kind_label(k) for k in self.kinds) or "no co-simulation or model exchange interface"

    @property
    def this_platform(self) -> str:
        return _platform_for(self.fmi_major)

    def binary(self, kind: str) -> str:
        """The path inside the archive of the library for `kind` on this machine."""
        return f"binaries/{self.this_platform}/{self.identifiers[kind]}{fmpy.sharedLibraryExtension}"

    def has_binary(self, kind: str) -> bool:
        return self.binary(kind) in self.files

    def names(self, causality: str) -> list[str]:
        return [v.name for v in self.variables.values() if v.causality == causality]

    def nearest(self, name: str, causality: str | None = None, n: int = 4) -> list[str]:
        return nearest_names(self, name, causality, n)


@dataclass(frozen=True)
class ModelInfo:
    path: Path
    fmi_version: str
    model_identifier: str                   # of the kind it is run as
    guid: str
    variables: Mapping[str, Variable]
    unzip_dir: Path
    kind: str = "cs"                        # run as: "cs" | "me"
    kinds: tuple[str, ...] = ("cs",)        # every kind the FMU provides
    platforms: tuple[str, ...] = ()
    states: tuple[str, ...] = ()            # ME: continuous states, state-vector order
    n_event_indicators: int = 0

    @property
    def fmi_major(self) -> int:
        return int(self.fmi_version.split(".")[0])

    @property
    def label(self) -> str:
        """e.g. 'FMI 2.0 model exchange'."""
        return f"FMI {self.fmi_version} {kind_label(self.kind)}"

    def names(self, causality: str) -> list[str]:
        return [v.name for v in self.variables.values() if v.causality == causality]

    def nearest(self, name: str, causality: str | None = None, n: int = 4) -> list[str]:
        return nearest_names(self, name, causality, n)


def nearest_names(model: ModelInfo | FmuDescription, name: str, causality: str | None = None,
                  n: int = 4, cutoff: float = 0.6) -> list[str]:
    """The variable names closest to `name` (difflib), those of `causality` first."""
    pool = [v.name for v in model.variables.values() if causality is None or v.causality == causality]
    near = difflib.get_close_matches(name, pool, n=n, cutoff=cutoff)
    if len(near) < n and causality is not None:
        near += [m for m in difflib.get_close_matches(name, list(model.variables), n=n, cutoff=cutoff)
                 if m not in near][:n - len(near)]
    return near


def missing_variable_message(model: ModelInfo | FmuDescription, name: str,
                             causality: str | None = None) -> str:
    near = nearest_names(model, name, causality)
    return (f"{model.path}: no variable '{name}'"
            + (f"; nearest: {', '.join(near)}" if near else ""))


def check_causality(model: ModelInfo | FmuDescription, name: str,
                    expected: str | Collection[str]) -> Variable:
    """The variable `name`, if its causality is `expected` (one name or several); otherwise
    ValueError naming the file, e.g. for a contract input mapped onto an FMU output."""
    accepted = (expected,) if isinstance(expected, str) else tuple(expected)
    var = model.variables.get(name)
    if var is None:
        raise ValueError(missing_variable_message(model, name, accepted[0]))
    if var.causality not in accepted:
        want = " or ".join(accepted)
        raise ValueError(f"{model.path}: variable '{name}' is {_article(var.causality)} {var.causality}, "
                         f"expected {_article(want)} {want}")
    return var


def _article(word: str) -> str:
    return "an" if word[:1] in "aeiou" else "a"


# -- reading and loading -------------------------------------------------------------------

def read_fmu(path: Path) -> FmuDescription:
    """Read an FMU's model description and archive listing; ValueError naming the file if it
    is not a valid FMU (not a zip, no or unreadable modelDescription.xml, no interface)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such FMU file")
    try:
        with zipfile.ZipFile(path) as archive:
            files = frozenset(archive.namelist())
    except (zipfile.BadZipFile, OSError) as exc:
        raise ValueError(f"{path}: not a valid FMU (not a zip archive: {exc})") from None
    if "modelDescription.xml" not in files:
        raise ValueError(f"{path}: not a valid FMU (no modelDescription.xml in the archive)")
    try:
        md = read_model_description(str(path), validate=False)
    except Exception as exc:  # fmpy raises plain Exceptions, lxml errors, BadZipFile (CRC) ...
        raise ValueError(f"{path}: not a valid FMU (modelDescription.xml cannot be read: {exc})") from None
    identifiers = {}
    if md.coSimulation is not None:
        identifiers["cs"] = md.coSimulation.modelIdentifier
    if md.modelExchange is not None:
        identifiers["me"] = md.modelExchange.modelIdentifier
    platforms = sorted({n.split("/")[1] for n in files
                        if n.startswith("binaries/") and n.count("/") >= 2 and not n.endswith("/")})
    variables = {v.name: Variable(v.name, v.valueReference, v.type, v.causality, v.variability,
                                  v.start, v.description or "") for v in md.modelVariables}
    direct = {}
    for unknown in md.outputs:
        inputs = tuple(d.name for d in unknown.dependencies or () if d.causality == "input")
        if inputs:
            direct[unknown.variable.name] = inputs
    states = []
    for i, unknown in enumerate(md.derivatives):
        state = getattr(unknown.variable, "derivative", None)
        states.append(state.name if state is not None else f"state{i}")
    return FmuDescription(path=path, fmi_version=str(md.fmiVersion), model_name=md.modelName or "",
                          guid=md.guid or "", identifiers=identifiers, variables=variables,
                          platforms=tuple(platforms), files=files,
                          has_sources=any(n.startswith("sources/") and not n.endswith("/") for n in files),
                          states=tuple(states), n_event_indicators=int(md.numberOfEventIndicators or 0),
                          generation_tool=md.generationTool or "", direct_inputs=direct)


def choose_kind(desc: FmuDescription, kind: str | None = None) -> str:
    """The kind to run `desc` as: `kind` if given (it must exist), else co-simulation if the
    FMU has it, else model exchange.  ValueError naming the file for what cannot be run."""
    if kind is not None and kind not in KIND_NAMES:
        raise ValueError(f"kind must be 'cs' (co-simulation) or 'me' (model exchange), not {kind!r}")
    if not desc.kinds:
        raise ValueError(f"{desc.path}: FMI {desc.fmi_version} FMU with neither a co-simulation nor a "
                         "model-exchange interface")
    if kind is not None and kind not in desc.kinds:
        raise ValueError(f"{desc.path}: asked for {kind_label(kind)}, but this FMI {desc.fmi_version} FMU "
                         f"provides only {desc.kinds_label}")
    chosen = kind or ("cs" if "cs" in desc.kinds else "me")
    if (desc.fmi_major, chosen) not in SUPPORTED:
        raise ValueError(f"{desc.path}: FMI {desc.fmi_version} {kind_label(chosen)} is not supported "
                         "(supported: FMI 2.0 co-simulation and model exchange, FMI 3.0 co-simulation)")
    return chosen


def check_binary(desc: FmuDescription, kind: str) -> None:
    if desc.has_binary(kind):
        return
    has = ", ".join(desc.platforms) if desc.platforms else "none"
    src = "; it ships C sources (sources/), which cpf does not compile" if desc.has_sources else ""
    raise ValueError(f"{desc.path}: no binary for this platform ({desc.this_platform}: "
                     f"{desc.binary(kind)} is missing); binaries present for: {has}{src}")


def load_model(path: Path, extract_root: Path, kind: str | None = None) -> ModelInfo:
    """Read and check an FMU (kind: None = co-simulation when it has it, or "cs" / "me");
    extract it once, keyed by content hash.  ValueError naming the file for bad input."""
    desc = read_fmu(path)
    chosen = choose_kind(desc, kind)
    check_binary(desc, chosen)
    path = desc.path
    digest = hashlib.sha256(path.read_bytes()).hexdigest()[:16]
    unzip_dir = Path(extract_root).resolve() / f"{path.stem}-{digest}"   # fmpy needs an absolute URI
    if not (unzip_dir / "modelDescription.xml").exists():
        unzip_dir.parent.mkdir(parents=True, exist_ok=True)
        # A folder of its own per process and thread: nodes on one host share the cache.
        tmp = Path(tempfile.mkdtemp(dir=unzip_dir.parent, prefix=unzip_dir.name + ".tmp"))
        try:
            fmpy.extract(str(path), unzipdir=str(tmp))
        except Exception as exc:  # a damaged member (CRC error, truncated data)
            shutil.rmtree(tmp, ignore_errors=True)
            raise ValueError(f"{path}: not a valid FMU (cannot be extracted: {exc})") from None
        try:
            tmp.rename(unzip_dir)
        except OSError:  # another process won the race: use its copy
            shutil.rmtree(tmp, ignore_errors=True)
    return ModelInfo(path, desc.fmi_version, desc.identifiers[chosen], desc.guid, desc.variables,
                     unzip_dir, kind=chosen, kinds=desc.kinds, platforms=desc.platforms,
                     states=desc.states if chosen == "me" else (),
                     n_event_indicators=desc.n_event_indicators if chosen == "me" else 0)


# -- logging -------------------------------------------------------------------------------

class _LogSink:
    """One FMI logger for all instances; keeps the newest messages per instance."""

    def __init__(self, keep: int = 40):
        self._messages: dict[str, deque[str]] = {}
        self._keep = keep
        self.callbacks = fmi2CallbackFunctions()
        self.callbacks.logger = fmi2CallbackLoggerTYPE(self._on_message)
        self.callbacks.allocateMemory = defaultCallbacks.allocateMemory
        self.callbacks.freeMemory = defaultCallbacks.freeMemory
        try:
            from fmpy.logging import addLoggerProxy  # formats the variadic message
            addLoggerProxy(ctypes.byref(self.callbacks))
        except Exception:  # older fmpy: messages arrive unformatted, still useful
            pass

    def _on_message(self, env, instance: bytes, status: int, category: bytes, message: bytes) -> None:
        name = instance.decode("utf-8", "replace") if instance else "?"
        self.add(name, status, message.decode("utf-8", "replace") if message else "")

    def add(self, instance: str, status: int, text: str) -> None:
        label = _STATUS[status] if 0 <= status < len(_STATUS) else str(status)
        self._messages.setdefault(instance, deque(maxlen=self._keep)).append(f"[{label}] {text}")

    def recent(self, instance: str) -> list[str]:
        return list(self._messages.get(instance, ()))

    def clear(self, instance: str) -> None:
        """Forget an instance's messages (a new instance of the same name starts clean)."""
        self._messages.pop(instance, None)


LOG = _LogSink()


# -- instances -----------------------------------------------------------------------------

@dataclass(frozen=True)
class IntegratorOptions:
    """How the master integrates a model-exchange instance (ignored for co-simulation)."""
    internal_step: float = 0.01        # s: RK4 sub-step; for dopri5 the largest step
    max_event_iterations: int = 100    # fmi2NewDiscreteStates calls per event before giving up
    method: str = "rk4"                # "rk4" (fixed step) or "dopri5" (adaptive, error controlled)
    rtol: float = 1e-6                 # dopri5: relative and absolute tolerance per state
    atol: float = 1e-8
    event_tolerance: float = 1e-10     # s: width of the bracket a state event is located in

    def __post_init__(self):
        if self.method not in ("rk4", "dopri5"):
            raise ValueError(f"solver: expected 'rk4' or 'dopri5', got {self.method!r}")
        if not (self.rtol > 0 and self.atol > 0):
            raise ValueError(f"rtol and atol must be > 0, got {self.rtol!r}, {self.atol!r}")
        if not (math.isfinite(self.internal_step) and self.internal_step > 0):
            raise ValueError(f"internal_step: expected a finite step > 0 s, got {self.internal_step!r}")
        if not (math.isfinite(self.event_tolerance) and self.event_tolerance > 0):
            raise ValueError(f"event_tolerance: expected a finite time > 0 s, got {self.event_tolerance!r}")
        if self.max_event_iterations < 1:
            raise ValueError(f"max_event_iterations: expected >= 1, got {self.max_event_iterations!r}")


class FmuInstance:
    """One instantiated FMU with batched, preallocated value access.

    `FmuInstance(model, name, options=None)` gives the driver for `model.kind` and FMI
    version (FMI 2.0 co-simulation, FMI 2.0 model exchange, FMI 3.0 co-simulation).
    """

    def __new__(cls, model: ModelInfo, name: str, options: IntegratorOptions | None = None):
        if cls is FmuInstance:
            key = (model.fmi_major, model.kind)
            cls = _DRIVERS.get(key)
            if cls is None:
                raise ValueError(f"{model.path}: FMI {model.fmi_version} {kind_label(model.kind)} "
                                 "is not supported")
        return super().__new__(cls)

    def __init__(self, model: ModelInfo, name: str, options: IntegratorOptions | None = None):
        self.model, self.name = model, name
        self.options = options or IntegratorOptions()
        self._time: float | None = None
        LOG.clear(name)

    def _call(self, what: str, fn: Callable):
        try:
            return fn()
        except FmuError:
            raise
        except Exception as exc:
            raise FmuError(self.name, self._time, f"{what} failed ({exc})", LOG.recent(self.name)) from None

    def _fail(self, what: str, time: float | None = None) -> FmuError:
        return FmuError(self.name, self._time if time is None else time, what, LOG.recent(self.name))

    def _check(self, status: int, what: str) -> None:
        if status > 1:  # Discard, Error, Fatal
            raise self._fail(f"{what} returned {_STATUS[status] if status < len(_STATUS) else status}")

    def variable(self, name: str) -> Variable:
        try:
            return self.model.variables[name]
        except KeyError:
            near = nearest_names(self.model, name)
            raise KeyError(f"FMU instance '{self.name}' ({self.model.path.name}) has no variable "
                           f"'{name}'{'; nearest: ' + ', '.join(near) if near else ''}") from None

    def _refs(self, names: Sequence[str], types: Collection[str], what: str) -> list[int]:
        refs = []
        for n in names:
            var = self.variable(n)
            if var.type not in types:
                raise ValueError(f"FMU instance '{self.name}' ({self.model.path.name}): variable '{n}' is "
                                 f"{var.type}, the {what} needs {' or '.join(sorted(types))}")
            refs.append(var.value_reference)
        return refs

    def _group_start(self, values: Mapping[str, object]) -> dict[str, tuple[list[int], list]]:
        by_type: dict[str, tuple[list[int], list]] = {}
        for name, value in values.items():
            var = self.variable(name)
            refs, vals = by_type.setdefault(var.type, ([], []))
            refs.append(var.value_reference)
            vals.append(value)
        return by_type

    # the public surface, per driver
    def set_start(self, values: Mapping[str, object]) -> None:
        raise NotImplementedError

    def initialize(self, start_time: float, stop_time: float) -> None:
        raise NotImplementedError

    def real_getter(self, names: Sequence[str]) -> Callable[[], ctypes.Array]:
        raise NotImplementedError

    def real_setter(self, names: Sequence[str]) -> Callable[[Sequence[float]], None]:
        raise NotImplementedError

    def boolean_setter(self, names: Sequence[str]) -> Callable[[Sequence[bool]], None]:
        raise NotImplementedError

    def do_step(self, time: float, step: float) -> None:
        raise NotImplementedError

    def close(self) -> None:
        """Terminate and free; never raises (called on every exit path)."""
        fmu = getattr(self, "_fmu", None)
        if fmu is None:
            return
        for fn in (fmu.terminate, fmu.freeInstance):
            try:
                fn()
            except Exception:
                pass
        self._fmu = None


class _Fmi2(FmuInstance):
    """What FMI 2.0 co-simulation and model exchange share: values, start, initialisation."""
    _fmu_class: type = FMU2Slave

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

    # Hot path: raw ctypes functions (fmpy's per-call wrapper costs more than the call)
    # with preallocated buffers; the status is checked here instead.
    def _raw(self, fname: str):
        return self._fmu._functions[fname], self._fmu.component

    def real_getter(self, names: Sequence[str]) -> Callable[[], ctypes.Array]:
        """A function returning the current values of `names` (one fmi2GetReal call)."""
        refs = self._refs(names, ("Real",), "real getter")
        vr = (ctypes.c_uint * len(refs))(*refs)
        out = (ctypes.c_double * len(refs))()
        (get, comp), n, check = self._raw("fmi2GetReal"), len(refs), self._check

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
        (set_, comp), n, check = self._raw("fmi2SetReal"), len(refs), self._check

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
        (set_, comp), n, check = self._raw("fmi2SetBoolean"), len(refs), self._check

        def write(values: Sequence[bool]) -> None:
            buf[:] = [1 if v else 0 for v in values]
            status = set_(comp, vr, n, buf)
            if status:
                check(status, "fmi2SetBoolean")
        return write


class _Fmi2CoSimulation(_Fmi2):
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
            self._do_step = self._raw("fmi2DoStep")
        fn, comp = self._do_step
        status = fn(comp, time, step, 1)
        if status > 1:
            raise FmuError(self.name, time, f"doStep from t = {time:.6g} s returned {_STATUS[status]}",
                           LOG.recent(self.name))


class _Fmi2ModelExchange(_Fmi2):
    """An FMI 2.0 model-exchange FMU integrated here (fixed-step RK4, see the module doc)."""
    _fmu_class = FMU2Model

    def __init__(self, model: ModelInfo, name: str, options: IntegratorOptions | None = None):
        super().__init__(model, name, options)
        nx, nz = len(model.states), model.n_event_indicators
        self._nx, self._nz = nx, nz
        # x, a stage's state, and k1..k4 as the rows of one (4, nx) block (one dot product
        # combines them): ctypes buffers for the FMU, numpy views for the arithmetic.
        self._x_c, self._xs_c = (ctypes.c_double * nx)(), (ctypes.c_double * nx)()
        self._K_c = (ctypes.c_double * (4 * nx))()
        self._k_c = [(ctypes.c_double * nx).from_buffer(self._K_c, 8 * i * nx) for i in range(4)]
        self._x, self._xs = (np.ctypeslib.as_array(b) if nx else np.zeros(0) for b in (self._x_c, self._xs_c))
        self._K = np.ctypeslib.as_array(self._K_c).reshape(4, nx) if nx else np.zeros((4, 0))
        self._k = list(self._K)
        self._weights = (0.0, np.zeros(4))        # (dt, dt/6 * (1, 2, 2, 1))
        self._z_c = (ctypes.c_double * nz)()
        self._z_prev = np.zeros(nz)
        self._z = np.ctypeslib.as_array(self._z_c) if nz else np.zeros(0)
        self._enter_event = ctypes.c_int(0)
        self._terminate = ctypes.c_int(0)
        self._next_event = math.inf
        self._fns = None

    def set_start(self, values: Mapping[str, object]) -> None:
        """Integrator settings ride along as start values the FMU does not have itself:
        internal_step, solver ("rk4" | "dopri5"), rtol, atol, event_tolerance (INTEGRATOR_KEYS)."""
        given = {k: values[k] for k in INTEGRATOR_KEYS if k in values and k not in self.model.variables}
        if given:
            values = {k: v for k, v in values.items() if k not in given}
            fields = {"internal_step": "internal_step", "solver": "method", "rtol": "rtol", "atol": "atol",
                      "event_tolerance": "event_tolerance"}
            try:
                self.options = replace(self.options, **{fields[k]: (v if k == "solver" else float(v))
                                                       for k, v in given.items()})
            except (TypeError, ValueError) as exc:
                raise ValueError(f"FMU instance '{self.name}' ({self.model.path.name}): {exc}") from None
        super().set_start(values)

    def initialize(self, start_time: float, stop_time: float) -> None:
        self._enter_initialization(start_time, stop_time)
        self._event_iteration("initialisation")
        self._after_event()
        if self._nz:
            self._z_prev[:] = self._z

    def _event_iteration(self, where: str) -> None:
        """fmi2NewDiscreteStates until no new discrete states are needed, then continuous-time
        mode; the next time event is remembered."""
        for _ in range(self.options.max_event_iterations):
            need, terminate, _, _, next_defined, next_time = self._call(
                "fmi2NewDiscreteStates", self._fmu.newDiscreteStates)
            if terminate:
                raise self._fail(f"the FMU requested termination (event iteration at {where})")
            if not need:
                break
        else:
            raise self._fail(f"event iteration at {where} did not converge in "
                             f"{self.options.max_event_iterations} fmi2NewDiscreteStates calls")
        self._next_event = next_time if next_defined else math.inf
        self._call("fmi2EnterContinuousTimeMode", self._fmu.enterContinuousTimeMode)

    def _after_event(self) -> None:
        """Read the (possibly re-initialised) states and the event indicators."""
        fmu = self._fmu
        if self._nx:
            self._call("fmi2GetContinuousStates", lambda: fmu.getContinuousStates(self._x_c, self._nx))
        if self._nz:
            self._call("fmi2GetEventIndicators", lambda: fmu.getEventIndicators(self._z_c, self._nz))

    def _event(self, time: float, why: str) -> None:
        self._call("fmi2EnterEventMode", self._fmu.enterEventMode)
        self._event_iteration(f"the {why} at t = {time:.9g} s")
        self._after_event()
        if self._nz:
            self._z_prev[:] = self._z

    def _functions(self):
        if self._fns is None:
            f = self._fmu._functions
            self._fns = (f["fmi2SetTime"], f["fmi2SetContinuousStates"], f["fmi2GetDerivatives"],
                         f["fmi2CompletedIntegratorStep"], f["fmi2GetEventIndicators"], self._fmu.component)
        return self._fns

    def _rk4(self, t0: float, t1: float, at_t0: bool) -> None:
        """One classical RK4 step of the states from t0 to t1; leaves the FMU at t1 with the new
        states.  `at_t0`: the FMU is already at (t0, x), the end of the previous sub-step."""
        dt = t1 - t0
        set_time, set_x, get_der, _, _, comp = self._functions()
        nx, check = self._nx, self._check
        x, xs, (k1, k2, k3, _) = self._x, self._xs, self._k
        x_c, xs_c, (k1_c, k2_c, k3_c, k4_c) = self._x_c, self._xs_c, self._k_c
        half = t0 + 0.5 * dt
        for stage_t, state_c, k_c, k_prev, a in ((t0, x_c, k1_c, None, 0.0), (half, xs_c, k2_c, k1, 0.5),
                                                 (half, xs_c, k3_c, k2, 0.5), (t1, xs_c, k4_c, k3, 1.0)):
            if k_prev is None:
                if not at_t0:
                    status = set_time(comp, stage_t)
                    if status:
                        check(status, f"fmi2SetTime({stage_t:.9g})")
                    if nx:
                        status = set_x(comp, state_c, nx)
                        if status:
                            check(status, f"fmi2SetContinuousStates at t = {stage_t:.9g} s")
            else:
                np.multiply(k_prev, a * dt, out=xs)
                xs += x
                status = set_time(comp, stage_t)
                if status:
                    check(status, f"fmi2SetTime({stage_t:.9g})")
                status = set_x(comp, state_c, nx) if nx else 0
                if status:
                    check(status, f"fmi2SetContinuousStates at t = {stage_t:.9g} s")
            status = get_der(comp, k_c, nx) if nx else 0
            if status:
                check(status, f"fmi2GetDerivatives at t = {stage_t:.9g} s (RK4 stage)")
        if nx:
            if abs(self._weights[0] - dt) > 1e-13 * dt:  # not for a rounding-level change
                self._weights = (dt, np.array([1.0, 2.0, 2.0, 1.0]) * (dt / 6.0))
            np.dot(self._weights[1], self._K, out=xs)
            x += xs
            if not math.isfinite(np.dot(x, x)) and not np.isfinite(x).all():
                bad = [f"{self.model.states[i]} = {float(x[i])!r}" for i in np.flatnonzero(~np.isfinite(x))]
                raise self._fail(f"state is not finite after the RK4 sub-step from t = {t0:.9g} s to "
                                 f"{t1:.9g} s: {', '.join(bad)}")
        status = set_time(comp, t1)
        if status:
            check(status, f"fmi2SetTime({t1:.9g})")
        if nx:
            status = set_x(comp, x_c, nx)
            if status:
                check(status, f"fmi2SetContinuousStates at t = {t1:.9g} s")

    # Dormand-Prince 5(4) tableau (Hairer, Norsett, Wanner; the method of MATLAB's ode45).
    _DP_C = (0.0, 1 / 5, 3 / 10, 4 / 5, 8 / 9, 1.0, 1.0)
    _DP_A = ((), (1 / 5,), (3 / 40, 9 / 40), (44 / 45, -56 / 15, 32 / 9),
             (19372 / 6561, -25360 / 2187, 64448 / 6561, -212 / 729),
             (9017 / 3168, -355 / 33, 46732 / 5247, 49 / 176, -5103 / 18656),
             (35 / 384, 0.0, 500 / 1113, 125 / 192, -2187 / 6784, 11 / 84))
    _DP_E = (71 / 57600, 0.0, -71 / 16695, 71 / 1920, -17253 / 339200, 22 / 525, -1 / 40)  # b5 - b4

    def _derivative(self, t: float, x: np.ndarray) -> np.ndarray:
        set_time, set_x, get_der, _, _, comp = self._functions()
        nx = self._nx
        self._xs[:] = x
        for status, what in ((set_time(comp, t), f"fmi2SetTime({t:.9g})"),
                             (set_x(comp, self._xs_c, nx), f"fmi2SetContinuousStates at t = {t:.9g} s"),
                             (get_der(comp, self._k_c[0], nx), f"fmi2GetDerivatives at t = {t:.9g} s")):
            if status:
                self._check(status, what)
        return self._k[0].copy()

    def _dopri5(self, t: float, t_end: float, at_t: bool) -> None:
        """Adaptive Dormand-Prince 5(4) from t to t_end with per-state tolerances; each accepted
        step ends with fmi2CompletedIntegratorStep and the state-event test."""
        if not self._nx:   # no states: nothing to integrate, indicators can only follow time
            self._rk4(t, t_end, at_t)
            crossed = self._crossed(t_end)
            if self._completed(t_end) or crossed:
                self._event(t_end, "state event" if crossed else "step event")
            return
        opts, eps = self.options, 1e-12 * max(1.0, abs(t_end))
        h = min(opts.internal_step, t_end - t)
        x = self._x.copy()
        k1 = self._derivative(t, x)
        while t < t_end - eps:
            h = min(h, t_end - t)
            ks = [k1]
            for i in range(1, 7):
                xi = x + h * sum(a * k for a, k in zip(self._DP_A[i], ks))
                ks.append(self._derivative(t + self._DP_C[i] * h, xi))
            x5 = xi  # stage 7 is evaluated at the 5th-order solution (FSAL)
            err = h * sum(e * k for e, k in zip(self._DP_E, ks))
            scale = opts.atol + opts.rtol * np.maximum(np.abs(x), np.abs(x5))
            ratio = float(np.sqrt(np.mean((err / scale) ** 2)))
            if not math.isfinite(ratio):
                bad = [f"{self.model.states[i]} = {float(x5[i])!r}" for i in np.flatnonzero(~np.isfinite(x5))]
                raise self._fail(f"state is not finite in the dopri5 step from t = {t:.9g} s (h = {h:.3g} s): "
                                 + (", ".join(bad) or "derivatives not finite"))
            if ratio <= 1.0:  # accept: the FMU is already at (t + h, x5) from the last stage
                t0, x0 = t, x
                t, x, k1 = t + h, x5, ks[6]
                self._x[:] = x
                crossed = self._crossed(t)
                if crossed:
                    t = self._locate(t0, x0, t)
                if self._completed(t) or crossed:
                    self._event(t, "state event" if crossed else "step event")
                    x = self._x.copy()   # the event may have re-initialised the states
                    k1 = self._derivative(t, x)
            h *= min(5.0, max(0.2, 0.9 * ratio ** -0.2 if ratio > 0 else 5.0))
            h = min(h, opts.internal_step)
            if h < 1e-12 * max(1.0, abs(t)):
                raise self._fail(f"dopri5 step size underflow at t = {t:.9g} s")

    def _crossed(self, t1: float) -> bool:
        """Read the event indicators at the FMU's (t1, x): has any changed sign since the last
        accepted point?  (Before fmi2CompletedIntegratorStep, which only sees accepted points.)"""
        if not self._nz:
            return False
        get_z, comp = self._functions()[4:]
        status = get_z(comp, self._z_c, self._nz)
        if status:
            self._check(status, f"fmi2GetEventIndicators at t = {t1:.9g} s")
        return bool(np.any((self._z > 0) != (self._z_prev > 0)))

    def _locate(self, t0: float, x0: np.ndarray, t1: float) -> float:
        """Bisect [t0, t1] for the first sign change of an indicator, each trial point one RK4
        step from (t0, x0); leave the FMU just after it, at (t_r, x(t_r)), and return t_r.
        The FMU is at (t1, x1), past the crossing, when called."""
        left, right, x_right = t0, t1, self._x.copy()
        tol = max(self.options.event_tolerance, 4e-16 * abs(t1))
        while right - left > tol:
            mid = 0.5 * (left + right)
            self._x[:] = x0
            self._rk4(t0, mid, False)
            if self._crossed(mid):
                right, x_right = mid, self._x.copy()
            else:
                left = mid
        self._x[:] = x_right
        set_time, set_x, _, _, _, comp = self._functions()
        for status, what in ((set_time(comp, right), f"fmi2SetTime({right:.9g})"),
                             (set_x(comp, self._x_c, self._nx), f"fmi2SetContinuousStates at t = {right:.9g} s")):
            if status:
                self._check(status, what)
        self._crossed(right)   # the indicators of the point the event iteration starts from
        return right

    def _completed(self, t1: float) -> bool:
        """fmi2CompletedIntegratorStep at an accepted point; True when the FMU asks for an event."""
        _, _, _, completed, _, comp = self._functions()
        status = completed(comp, 1, ctypes.byref(self._enter_event), ctypes.byref(self._terminate))
        if status:
            self._check(status, f"fmi2CompletedIntegratorStep at t = {t1:.9g} s")
        if self._terminate.value:
            raise self._fail(f"the FMU requested termination at t = {t1:.9g} s (fmi2CompletedIntegratorStep)")
        if self._nz:
            self._z_prev[:] = self._z
        return bool(self._enter_event.value)

    def do_step(self, time: float, step: float) -> None:
        """Integrate from `time` to `time + step` (errors carry `time`, the communication point,
        and say which sub-step or stage failed)."""
        self._time = time
        t_end = time + step
        eps = 1e-12 * max(1.0, abs(t_end))
        t, at_t = time, False     # the FMU's time may differ from `time` by rounding: set it
        while t < t_end - eps:
            if self._next_event <= t + eps:        # due now
                self._event(t, "time event")
                at_t = True
                continue
            seg_end, time_event = t_end, False
            if self._next_event <= t_end + eps:
                seg_end, time_event = min(self._next_event, t_end), True
            if self.options.method == "dopri5":
                self._dopri5(t, seg_end, at_t)
                at_t = True
                if time_event:
                    self._event(seg_end, "time event")
                t = seg_end
                continue
            t = self._rk4_segment(t, seg_end, at_t)
            at_t = True
            if t >= seg_end - eps:
                if time_event:
                    self._event(seg_end, "time event")
                t = seg_end

    def _rk4_segment(self, t: float, seg_end: float, at_t: bool) -> float:
        """Equal RK4 sub-steps from t to seg_end, or up to the first state event (located and
        handled): returns the time reached."""
        n = max(1, math.ceil((seg_end - t) / self.options.internal_step - 1e-9))
        dt = (seg_end - t) / n
        watch = self._nz > 0
        for i in range(n):
            t0 = t + i * dt
            t1 = seg_end if i == n - 1 else t + (i + 1) * dt
            x0 = self._x.copy() if watch else None
            self._rk4(t0, t1, at_t or i > 0)
            if watch and self._crossed(t1):
                t_r = self._locate(t0, x0, t1)
                self._completed(t_r)
                self._event(t_r, "state event")
                return t_r
            if self._completed(t1):
                self._event(t1, "step event")
        return seg_end


class _Fmi3CoSimulation(FmuInstance):
    """An FMI 3.0 co-simulation FMU through fmpy's FMU3Slave (fmi3DoStep; Float64 and Float32
    values read and written as doubles, Boolean inputs)."""

    _SETTERS = {"Float64": ("setFloat64", float), "Float32": ("setFloat32", float),
                "Int8": ("setInt8", int), "UInt8": ("setUInt8", int), "Int16": ("setInt16", int),
                "UInt16": ("setUInt16", int), "Int32": ("setInt32", int), "UInt32": ("setUInt32", int),
                "Int64": ("setInt64", int), "UInt64": ("setUInt64", int), "Enumeration": ("setInt64", int),
                "Boolean": ("setBoolean", bool), "String": ("setString", str)}

    def __init__(self, model: ModelInfo, name: str, options: IntegratorOptions | None = None):
        super().__init__(model, name, options)
        from fmpy.fmi3 import FMU3Slave
        self._fmu = self._call("loading the FMU's shared library", lambda: FMU3Slave(
            guid=model.guid, unzipDirectory=str(model.unzip_dir), modelIdentifier=model.model_identifier,
            instanceName=name))

        def on_message(env, status, category, message):  # FMI 3 messages come formatted
            LOG.add(name, int(status), message.decode("utf-8", "replace") if message else "")

        self._call("fmi3InstantiateCoSimulation",
                   lambda: self._fmu.instantiate(loggingOn=True, logMessage=on_message))
        self._flags = [ctypes.c_bool(), ctypes.c_bool(), ctypes.c_bool(), ctypes.c_double()]
        self._do_step = None

    def set_start(self, values: Mapping[str, object]) -> None:
        for type_, (refs, vals) in self._group_start(values).items():
            if type_ not in self._SETTERS:
                raise ValueError(f"FMU instance '{self.name}' ({self.model.path.name}): cannot set start "
                                 f"values of FMI 3 type {type_}")
            method, conv = self._SETTERS[type_]
            vals = [conv(v) for v in vals]
            self._call(f"setting {type_} start values", lambda: getattr(self._fmu, method)(refs, vals))

    def initialize(self, start_time: float, stop_time: float) -> None:
        self._time = start_time
        self._call("fmi3EnterInitializationMode",
                   lambda: self._fmu.enterInitializationMode(startTime=start_time, stopTime=stop_time))
        self._call("fmi3ExitInitializationMode", self._fmu.exitInitializationMode)

    def _raw(self, fname: str):
        return self._fmu._functions[fname], self._fmu.component

    # FMI 3 real types the master reads and writes as doubles: (get, set, C type).
    _REALS = {"Float64": ("fmi3GetFloat64", "fmi3SetFloat64", ctypes.c_double),
              "Float32": ("fmi3GetFloat32", "fmi3SetFloat32", ctypes.c_float)}

    def _real_calls(self, names: Sequence[str], what: str, side: int) -> list[tuple]:
        """One raw call per FMI 3 type among `names`: (function, name, refs, buffer, positions)."""
        refs = self._refs(names, self._REALS, what)
        groups: dict[str, tuple[list[int], list[int]]] = {}
        for pos, (name, ref) in enumerate(zip(names, refs)):
            vrs, positions = groups.setdefault(self.variable(name).type, ([], []))
            vrs.append(ref)
            positions.append(pos)
        calls = []
        for type_, (vrs, positions) in groups.items():
            fname, ctype = self._REALS[type_][side], self._REALS[type_][2]
            calls.append((self._raw(fname)[0], fname, (ctypes.c_uint * len(vrs))(*vrs), (ctype * len(vrs))(),
                          positions))
        return calls

    def real_getter(self, names: Sequence[str]) -> Callable[[], ctypes.Array]:
        calls, comp, check = self._real_calls(names, "real getter", 0), self._fmu.component, self._check
        if len(calls) == 1 and calls[0][1] == "fmi3GetFloat64":   # the common case: one call, no copy
            get, fname, vr, out, _ = calls[0]
            n = len(vr)

            def read() -> ctypes.Array:
                status = get(comp, vr, n, out, n)
                if status:
                    check(status, fname)
                return out
            return read
        out = (ctypes.c_double * len(names))()

        def read_mixed() -> ctypes.Array:
            for get, fname, vr, buf, positions in calls:
                status = get(comp, vr, len(vr), buf, len(vr))
                if status:
                    check(status, fname)
                for value, pos in zip(buf, positions):
                    out[pos] = value
            return out
        return read_mixed

    def real_setter(self, names: Sequence[str]) -> Callable[[Sequence[float]], None]:
        calls, comp, check = self._real_calls(names, "real setter", 1), self._fmu.component, self._check

        def write(values: Sequence[float]) -> None:
            for set_, fname, vr, buf, positions in calls:
                buf[:] = [values[pos] for pos in positions]
                status = set_(comp, vr, len(vr), buf, len(vr))
                if status:
                    check(status, fname)
        return write

    def boolean_setter(self, names: Sequence[str]) -> Callable[[Sequence[bool]], None]:
        refs = self._refs(names, ("Boolean",), "boolean setter")
        vr = (ctypes.c_uint * len(refs))(*refs)
        buf = (ctypes.c_bool * len(refs))()
        (set_, comp), n, check = self._raw("fmi3SetBoolean"), len(refs), self._check

        def write(values: Sequence[bool]) -> None:
            buf[:] = [bool(v) for v in values]
            status = set_(comp, vr, n, buf, n)
            if status:
                check(status, "fmi3SetBoolean")
        return write

    def do_step(self, time: float, step: float) -> None:
        self._time = time
        if self._do_step is None:
            self._do_step = self._raw("fmi3DoStep")
        (fn, comp), (event, terminate, early, last) = self._do_step, self._flags
        status = fn(comp, time, step, True, ctypes.byref(event), ctypes.byref(terminate),
                    ctypes.byref(early), ctypes.byref(last))
        if status > 1:
            raise FmuError(self.name, time, f"fmi3DoStep from t = {time:.6g} s returned {_STATUS[status]}",
                           LOG.recent(self.name))
        if terminate.value:
            raise FmuError(self.name, time, f"the FMU requested termination in fmi3DoStep from t = {time:.6g} s",
                           LOG.recent(self.name))


_DRIVERS: dict[tuple[int, str], type[FmuInstance]] = {
    (2, "cs"): _Fmi2CoSimulation, (2, "me"): _Fmi2ModelExchange, (3, "cs"): _Fmi3CoSimulation}
