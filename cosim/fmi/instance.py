"""The surface every FMU instance offers the master, and what the drivers share.

`FmuInstance` is the protocol the master depends on (a fake with the same methods runs in
its tests); `InstanceBase` holds the drivers' common plumbing: errors that carry the
instance name, the simulation time, the FMU's warnings and errors and where its whole log is,
and variable look-ups.
"""
from __future__ import annotations

from pathlib import Path
from typing import Callable, Collection, Mapping, Protocol, Sequence, runtime_checkable

from .description import Variable, nearest_names
from .integrators import IntegratorOptions
from .loading import ModelInfo
from .log import LOG, status_name


class FmuError(RuntimeError):
    """An FMU failed: carries the instance name, the simulation time, the FMU's newest warnings
    and errors (`log`; default: what the log sink holds for the instance) and where the whole
    FMU log of the run is (`log_file`; default: the sink's open file, if any)."""

    def __init__(self, instance: str, time: float | None, what: str, log: Sequence[str] | None = None,
                 log_file: Path | None = None):
        self.instance, self.time, self.what = instance, time, what
        self.log = tuple(LOG.problems(instance) if log is None else log)
        self.log_file = LOG.path if log_file is None else log_file
        at = f" at t = {time:.6g} s" if time is not None else ""
        detail = ("\n  FMU warnings and errors:\n    " + "\n    ".join(self.log)) if self.log else ""
        if self.log_file is not None:
            detail += f"\n  whole FMU log: {self.log_file}"
        super().__init__(f"FMU instance '{instance}'{at}: {what}{detail}")


@runtime_checkable
class FmuInstance(Protocol):
    """One instantiated FMU with batched value access, whatever its kind and FMI version.

    The getters and setters are built once (at wiring) and called every step."""
    name: str

    def set_start(self, values: Mapping[str, object]) -> None: ...

    def initialize(self, start_time: float, stop_time: float) -> None: ...

    def real_getter(self, names: Sequence[str]) -> Callable[[], Sequence[float]]: ...

    def real_setter(self, names: Sequence[str]) -> Callable[[Sequence[float]], None]: ...

    def boolean_setter(self, names: Sequence[str]) -> Callable[[Sequence[bool]], None]: ...

    def value_getter(self, names: Sequence[str]) -> Callable[[], Sequence[float]]:
        """Current values of `names` as numbers, whatever their FMI type (Real: real_getter)."""
        ...

    def value_setter(self, names: Sequence[str]) -> Callable[[Sequence[float]], None]:
        """Set `names` from numbers, whatever their FMI type (Real: real_setter)."""
        ...

    def do_step(self, time: float, step: float) -> None: ...

    def close(self) -> None:
        """Terminate and free; never raises (called on every exit path)."""


# FMI types read and written as doubles in one call (the hot path): FMI 2.0 and 3.0 names.
REAL_TYPES = frozenset({"Real", "Float64", "Float32"})


class FmuTerminated(FmuError):
    """The FMU asked to end the simulation (fmi2Terminated after fmi2DoStep's fmi2Discard,
    fmi3DoStep's terminateSimulation, terminateSimulation in model-exchange event handling).
    `reached`: the time up to which its state is valid (the last successful time)."""

    def __init__(self, instance: str, time: float | None, what: str, reached: float):
        super().__init__(instance, time, what)
        self.reached = reached


class InstanceBase:
    """What every driver shares: the model, the name, errors and variable look-ups."""
    # FMI type -> (fmpy getter, fmpy setter, conversion) for the types read and written value
    # by value through fmpy (not Real); each driver fills it for its FMI version.
    _TYPED: Mapping[str, tuple[str, str, Callable]] = {}

    def __init__(self, model: ModelInfo, name: str, options: IntegratorOptions | None = None):
        self.model, self.name = model, name
        self.options = options or IntegratorOptions()
        self._time: float | None = None
        self._fmu = None
        LOG.clear(name)

    def _call(self, what: str, fn: Callable):
        try:
            return fn()
        except FmuError:
            raise
        except Exception as exc:
            raise FmuError(self.name, self._time, f"{what} failed ({exc})") from None

    def _fail(self, what: str, time: float | None = None) -> FmuError:
        return FmuError(self.name, self._time if time is None else time, what)

    def _check(self, status: int, what: str) -> None:
        if status > 1:  # Discard, Error, Fatal
            raise self._fail(f"{what} returned {status_name(status)}")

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

    def value_getter(self, names: Sequence[str]) -> Callable[[], Sequence[float]]:
        """Current values of `names` as numbers: Real types in one raw call (real_getter), the
        others (Integer, Boolean, enumerations) through fmpy, a call per type; Boolean as 0/1."""
        names, kinds, real_pos = self._kinds(names)
        if len(real_pos) == len(names):
            return self.real_getter(names)
        real_get = self.real_getter([names[i] for i in real_pos]) if real_pos else None
        typed = self._typed_calls(names, kinds, 0, "value getter")
        out = [0.0] * len(names)

        def read() -> list[float]:
            if real_get is not None:
                for i, value in zip(real_pos, real_get()):
                    out[i] = value
            for get, refs, positions, _ in typed:
                for i, value in zip(positions, get(refs)):
                    out[i] = float(value)
            return out
        return read

    def value_setter(self, names: Sequence[str]) -> Callable[[Sequence[float]], None]:
        """Set `names` from numbers: Real types in one raw call, the others through fmpy (an
        Integer rounded to the nearest, a Boolean true when non-zero)."""
        names, kinds, real_pos = self._kinds(names)
        if len(real_pos) == len(names):
            return self._plain_real_setter(names)
        real_set = self._plain_real_setter([names[i] for i in real_pos]) if real_pos else None
        typed = self._typed_calls(names, kinds, 1, "value setter")

        def write(values: Sequence[float]) -> None:
            if real_set is not None:
                real_set([values[i] for i in real_pos])
            for set_, refs, positions, conv in typed:
                self._call(f"setting {len(refs)} values", lambda: set_(refs, [conv(values[i]) for i in positions]))
        return write

    def _kinds(self, names: Sequence[str]) -> tuple[list[str], list[str], list[int]]:
        """(names, their FMI types, the positions of the Real ones)."""
        names = list(names)
        kinds = [self.variable(n).type for n in names]
        return names, kinds, [i for i, k in enumerate(kinds) if k in REAL_TYPES]

    def _plain_real_setter(self, names: Sequence[str]) -> Callable[[Sequence[float]], None]:
        """The driver's own real setter (a model-exchange driver wraps its public one in events)."""
        return self.real_setter(names)

    def string_getter(self, names: Sequence[str]) -> Callable[[], list[str]]:
        """Current values of String variables `names` (read through fmpy)."""
        refs = self._refs(names, ("String",), "string getter")
        get = self._fmu.getString
        return lambda: [v.decode() if isinstance(v, bytes) else str(v) for v in get(refs)]

    def _typed_calls(self, names: Sequence[str], kinds: Sequence[str], side: int, what: str) -> list[tuple]:
        """(fmpy function, value references, positions in `names`, conversion) per non-Real type."""
        groups: dict[str, tuple[list[int], list[int]]] = {}
        for i, (name, kind) in enumerate(zip(names, kinds)):
            if kind in REAL_TYPES:
                continue
            if kind not in self._TYPED:
                raise ValueError(f"FMU instance '{self.name}' ({self.model.path.name}): variable '{name}' is "
                                 f"{kind}, which the {what} cannot carry as a number")
            refs, positions = groups.setdefault(kind, ([], []))
            refs.append(self.variable(name).value_reference)
            positions.append(i)
        return [(getattr(self._fmu, self._TYPED[k][side]), refs, positions, self._TYPED[k][2])
                for k, (refs, positions) in groups.items()]

    def _group_start(self, values: Mapping[str, object]) -> dict[str, tuple[list[int], list]]:
        by_type: dict[str, tuple[list[int], list]] = {}
        for name, value in values.items():
            var = self.variable(name)
            refs, vals = by_type.setdefault(var.type, ([], []))
            refs.append(var.value_reference)
            vals.append(value)
        return by_type

    def _raw(self, fname: str):
        """Hot path: a raw ctypes function (fmpy's per-call wrapper costs more than the call)
        and the component; callers check the status themselves."""
        return self._fmu._functions[fname], self._fmu.component

    def close(self) -> None:
        """Terminate and free; never raises (called on every exit path)."""
        fmu = self._fmu
        if fmu is None:
            return
        for fn in (fmu.terminate, fmu.freeInstance):
            try:
                fn()
            except Exception:
                pass
        self._fmu = None
