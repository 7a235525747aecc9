"""FMI 3.0 co-simulation instances through fmpy's FMU3Slave (fmi3DoStep)."""
from __future__ import annotations

import ctypes
from typing import Callable, Mapping, Sequence

from .instance import FmuError, FmuTerminated, InstanceBase
from .integrators import IntegratorOptions
from .loading import ModelInfo
from .log import LOG, status_name


class Fmi3CoSimulation(InstanceBase):
    """An FMI 3.0 co-simulation FMU through fmpy's FMU3Slave (fmi3DoStep; Float64 and Float32
    values read and written as doubles, Boolean inputs)."""

    _SETTERS = {"Float64": ("setFloat64", float), "Float32": ("setFloat32", float),
                "Int8": ("setInt8", int), "UInt8": ("setUInt8", int), "Int16": ("setInt16", int),
                "UInt16": ("setUInt16", int), "Int32": ("setInt32", int), "UInt32": ("setUInt32", int),
                "Int64": ("setInt64", int), "UInt64": ("setUInt64", int), "Enumeration": ("setInt64", int),
                "Boolean": ("setBoolean", bool), "String": ("setString", str)}

    _TYPED = {**{t: (f"get{t}", f"set{t}", lambda v: int(round(v)))
                 for t in ("Int8", "UInt8", "Int16", "UInt16", "Int32", "UInt32", "Int64", "UInt64")},
              "Enumeration": ("getInt64", "setInt64", lambda v: int(round(v))),
              "Boolean": ("getBoolean", "setBoolean", bool)}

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
        if terminate.value and status <= 2:   # OK or Discard, with the request to end
            reached = last.value if early.value else time + step
            raise FmuTerminated(self.name, time, f"the FMU ended the simulation at t = {reached:.9g} s "
                                f"(fmi3DoStep from t = {time:.6g} s: terminateSimulation)", reached)
        if status > 1:
            raise FmuError(self.name, time, f"fmi3DoStep from t = {time:.6g} s returned {status_name(status)}")
