"""A narrow layer over fmpy for FMI 2.0 co-simulation FMUs.

Below: fmpy's FMU2Slave (raw FMI calls).  Here: a typed record of the model
description, persistent extraction (so numba's compiled cache inside a pythonfmu FMU
survives between runs), a logger that keeps each instance's recent messages, batched
getters/setters with preallocated ctypes buffers, and errors that name the instance,
the simulation time and the FMU's own log.
"""
from __future__ import annotations

import ctypes
import hashlib
import platform
import shutil
import threading
import zipfile
from collections import deque
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Mapping, Sequence

import fmpy
from fmpy import read_model_description
from fmpy.fmi2 import FMU2Slave, defaultCallbacks, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE

_STATUS = ("OK", "WARNING", "DISCARD", "ERROR", "FATAL", "PENDING")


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
    type: str           # Real | Integer | Boolean | String | Enumeration
    causality: str
    variability: str
    start: object
    description: str


@dataclass(frozen=True)
class ModelInfo:
    path: Path
    fmi_version: str
    model_identifier: str
    guid: str
    variables: Mapping[str, Variable]
    unzip_dir: Path

    def names(self, causality: str) -> list[str]:
        return [v.name for v in self.variables.values() if v.causality == causality]


def _platform_tag() -> str:
    system = {"Linux": "linux", "Windows": "win", "Darwin": "darwin"}[platform.system()]
    return f"{system}64"


def load_model(path: Path, extract_root: Path) -> ModelInfo:
    """Read and check an FMI 2.0 co-simulation FMU; extract it once, keyed by content hash."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such FMU file")
    if not zipfile.is_zipfile(path):
        raise ValueError(f"{path}: not a valid FMU (not a zip archive)")
    md = read_model_description(str(path), validate=False)
    if md.fmiVersion != "2.0" or md.coSimulation is None:
        kinds = [k for k in ("coSimulation", "modelExchange") if getattr(md, k) is not None]
        raise ValueError(f"{path}: expected an FMI 2.0 co-simulation FMU, found FMI {md.fmiVersion} {kinds}")
    identifier = md.coSimulation.modelIdentifier
    with zipfile.ZipFile(path) as archive:
        binaries = {n.split("/")[1] for n in archive.namelist() if n.startswith("binaries/") and n.count("/") >= 2}
    if _platform_tag() not in binaries:
        raise ValueError(f"{path}: no binary for {_platform_tag()}; the FMU has {sorted(binaries) or 'none'}")
    digest = hashlib.sha256(path.read_bytes()).hexdigest()[:16]
    unzip_dir = Path(extract_root) / f"{path.stem}-{digest}"
    if not (unzip_dir / "modelDescription.xml").exists():
        tmp = unzip_dir.with_name(unzip_dir.name + f".tmp{threading.get_ident()}")
        shutil.rmtree(tmp, ignore_errors=True)
        fmpy.extract(str(path), unzipdir=str(tmp))
        try:
            tmp.rename(unzip_dir)
        except OSError:  # another process won the race: use its copy
            shutil.rmtree(tmp, ignore_errors=True)
    variables = {v.name: Variable(v.name, v.valueReference, v.type, v.causality, v.variability,
                                  v.start, v.description or "") for v in md.modelVariables}
    return ModelInfo(path, md.fmiVersion, identifier, md.guid, variables, unzip_dir)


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
        text = message.decode("utf-8", "replace") if message else ""
        self._messages.setdefault(name, deque(maxlen=self._keep)).append(f"[{_STATUS[status]}] {text}")

    def recent(self, instance: str) -> list[str]:
        return list(self._messages.get(instance, ()))


LOG = _LogSink()


class FmuInstance:
    """One instantiated co-simulation slave with batched, preallocated value access."""

    def __init__(self, model: ModelInfo, name: str):
        self.model, self.name = model, name
        self._slave = FMU2Slave(guid=model.guid, unzipDirectory=str(model.unzip_dir),
                                modelIdentifier=model.model_identifier, instanceName=name)
        self._time: float | None = None
        self._do_step = None
        self._call("instantiate", lambda: self._slave.instantiate(callbacks=LOG.callbacks, loggingOn=True))

    def _call(self, what: str, fn: Callable):
        try:
            return fn()
        except Exception as exc:
            raise FmuError(self.name, self._time, f"{what} failed ({exc})", LOG.recent(self.name)) from None

    def variable(self, name: str) -> Variable:
        try:
            return self.model.variables[name]
        except KeyError:
            import difflib
            near = difflib.get_close_matches(name, self.model.variables, n=4)
            raise KeyError(f"FMU instance '{self.name}' ({self.model.path.name}) has no variable "
                           f"'{name}'{'; nearest: ' + ', '.join(near) if near else ''}") from None

    def set_start(self, values: Mapping[str, object]) -> None:
        """Set start values of parameters and inputs, grouped by type."""
        by_type: dict[str, tuple[list[int], list]] = {}
        for name, value in values.items():
            var = self.variable(name)
            refs, vals = by_type.setdefault(var.type, ([], []))
            refs.append(var.value_reference)
            vals.append(value)
        setters = {"Real": self._slave.setReal, "Integer": self._slave.setInteger,
                   "Boolean": self._slave.setBoolean, "String": self._slave.setString}
        for type_, (refs, vals) in by_type.items():
            if type_ == "Real":
                vals = [float(v) for v in vals]
            elif type_ in ("Integer", "Enumeration"):
                type_, vals = "Integer", [int(v) for v in vals]
            elif type_ == "Boolean":
                vals = [bool(v) for v in vals]
            self._call(f"setting {type_} start values", lambda: setters[type_](refs, vals))

    def initialize(self, start_time: float, stop_time: float) -> None:
        self._time = start_time
        self._call("setupExperiment", lambda: self._slave.setupExperiment(startTime=start_time, stopTime=stop_time))
        self._call("enterInitializationMode", self._slave.enterInitializationMode)
        self._call("exitInitializationMode", self._slave.exitInitializationMode)

    # Hot path: raw ctypes functions (fmpy's per-call wrapper costs more than the call)
    # with preallocated buffers; the status is checked here instead.
    def _raw(self, fname: str):
        return self._slave._functions[fname], self._slave.component

    def _check(self, status: int, what: str) -> None:
        if status > 1:  # fmi2Discard, fmi2Error, fmi2Fatal
            raise FmuError(self.name, self._time, f"{what} returned {_STATUS[status]}", LOG.recent(self.name))

    def real_getter(self, names: Sequence[str]) -> Callable[[], ctypes.Array]:
        """A function returning the current values of `names` (one fmi2GetReal call)."""
        refs = [self.variable(n).value_reference for n in names]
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
        refs = [self.variable(n).value_reference for n in names]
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
        refs = [self.variable(n).value_reference for n in names]
        vr = (ctypes.c_uint * len(refs))(*refs)
        buf = (ctypes.c_int * len(refs))()
        (set_, comp), n, check = self._raw("fmi2SetBoolean"), len(refs), self._check

        def write(values: Sequence[bool]) -> None:
            buf[:] = [1 if v else 0 for v in values]
            status = set_(comp, vr, n, buf)
            if status:
                check(status, "fmi2SetBoolean")
        return write

    def do_step(self, time: float, step: float) -> None:
        self._time = time
        if self._do_step is None:
            self._do_step = self._raw("fmi2DoStep")
        fn, comp = self._do_step
        status = fn(comp, time, step, 1)
        if status > 1:
            raise FmuError(self.name, time, f"doStep from t = {time:.6g} s returned {_STATUS[status]}",
                           LOG.recent(self.name))

    def close(self) -> None:
        """Terminate and free; never raises (called on every exit path)."""
        for fn in (self._slave.terminate, self._slave.freeInstance):
            try:
                fn()
            except Exception:
                pass
