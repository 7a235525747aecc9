"""Small helpers shared by the pythonfmu slave classes (bundled into every FMU).

- Declarative registration of parameters from the physics ParamSpec tables.
- Outputs declared with initial=exact (fmpy validate rejects pythonfmu's default).
- Exceptions inside FMU calls reach a master only as "fatal, unknown error": `guarded`
  logs the traceback through the FMU logger first, so the master can show it.
"""
from __future__ import annotations

import functools
import operator
import traceback
from typing import Callable, Iterable

from pythonfmu import Boolean, Fmi2Causality, Fmi2Initial, Fmi2Variability, Integer, Real, String
from pythonfmu.enums import Fmi2Status

# What the FMU needs where it runs: its model description and documentation say it, and the
# shim's ImportError (fmus/bundle.py) repeats it when something is missing.
RUNTIME_NEEDS = ("Needs on the target: a host process that runs CPython 3.11 or newer (FMPy, libcosimpy, "
                 "ecospy; a C host must load libpython, e.g. LD_PRELOAD) with numpy >= 1.26 importable "
                 "(scipy too for waypoint paths); compiled kernels from a C compiler (cc, gcc or $CC) or "
                 "numba, else the slower pure-Python physics.")


def register_parameters(slave, specs: Iterable, prefix: str = "") -> list[str]:
    """Register each ParamSpec as a fixed Real parameter named prefix+name."""
    names = []
    for spec in specs:
        name = prefix + spec.name
        setattr(slave, name, float(spec.default))
        slave.register_variable(Real(name, causality=Fmi2Causality.parameter,
                                     variability=Fmi2Variability.fixed,
                                     description=f"{spec.doc} [{spec.unit}]"))
        names.append(name)
    return names


def real_parameter(slave, name: str, default: float, doc: str) -> None:
    setattr(slave, name, float(default))
    slave.register_variable(Real(name, causality=Fmi2Causality.parameter,
                                 variability=Fmi2Variability.fixed, description=doc))


def integer_parameter(slave, name: str, default: int, doc: str) -> None:
    setattr(slave, name, int(default))
    slave.register_variable(Integer(name, causality=Fmi2Causality.parameter,
                                    variability=Fmi2Variability.fixed, description=doc))


def boolean_parameter(slave, name: str, default: bool, doc: str) -> None:
    setattr(slave, name, bool(default))
    slave.register_variable(Boolean(name, causality=Fmi2Causality.parameter,
                                    variability=Fmi2Variability.fixed, description=doc))


def string_parameter(slave, name: str, default: str, doc: str) -> None:
    setattr(slave, name, str(default))
    slave.register_variable(String(name, causality=Fmi2Causality.parameter,
                                   variability=Fmi2Variability.fixed, description=doc))


def choice_parameters(slave, choices: Iterable[tuple[str, object, str, str]]) -> list[str]:
    """Register (name, default, "String" | "Integer", doc) parameters; returns their names."""
    names = []
    for name, default, kind, doc in choices:
        (string_parameter if kind == "String" else integer_parameter)(slave, name, default, doc)
        names.append(name)
    return names


def real_output(slave, name: str, doc: str, getter: Callable[[], float] | None = None) -> None:
    if getter is None:
        setattr(slave, name, 0.0)
    slave.register_variable(Real(name, causality=Fmi2Causality.output,
                                 variability=Fmi2Variability.continuous,
                                 initial=Fmi2Initial.exact, description=doc, getter=getter))


class FastRealGetters:
    """Mixin: fmi2GetReal and fmi2SetReal through a plan made once per list of value references.

    pythonfmu's get_real/set_real look every variable up, check its type and call its getter
    or setter one by one; masters read and set the same lists every step, so this is the FMU's
    hot path.  Outputs declared with `list_outputs` (values held in one list the slave replaces
    in do_step) are read with one itemgetter over that list.  A value reference that is not a
    Real (or a Real without a setter) goes to pythonfmu, which raises its own error.
    """

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self._get_plans: dict[tuple, Callable[[], list]] = {}   # value references -> reader
        self._set_plans: dict[tuple, list[Callable]] = {}       # value references -> setters
        self._initializing = False

    # Outputs are valid in initialization mode too: hosts that propagate start values through
    # feed-through before the first step (libcosim, Ecos) read them there.  A slave's
    # `start()` sets its state and outputs from the parameters and inputs set so far; it runs
    # at every read in initialization mode and once more at its exit.
    def enter_initialization_mode(self):
        self._initializing = True

    def exit_initialization_mode(self):
        self._initializing = False
        self.start()

    def start(self) -> None:
        """Set the state and outputs from the parameters and inputs (a slave with a state)."""

    def get_real(self, vrs):
        if self._initializing:
            try:
                self.start()
            except Exception:   # parameters still incomplete: exit_initialization_mode says why
                pass
        key = tuple(vrs)
        plan = self._get_plans.get(key)
        if plan is None:
            plan = self._get_plan(key)
            if plan is None:
                return super().get_real(vrs)  # raises pythonfmu's own TypeError
            self._get_plans[key] = plan
        return plan()

    def _get_plan(self, vrs: tuple) -> Callable[[], list] | None:
        listed = self.__dict__.get("_listed_outputs", {})   # vr -> (attribute, index)
        places = [listed.get(vr) for vr in vrs]
        attrs = {p[0] for p in places if p is not None}
        if vrs and None not in places and len(attrs) == 1:
            attr, index = attrs.pop(), [i for _, i in places]
            if len(index) == 1:
                i = index[0]
                return lambda: [getattr(self, attr)[i]]
            pick = operator.itemgetter(*index)
            return lambda: list(pick(getattr(self, attr)))
        variables = self.vars
        if not all(isinstance(variables.get(vr), Real) for vr in vrs):
            return None
        getters = [variables[vr].getter for vr in vrs]
        return lambda: [get() for get in getters]

    def set_real(self, vrs, values):
        key = tuple(vrs)
        setters = self._set_plans.get(key)
        if setters is None:
            variables = self.vars
            setters = [variables[vr].setter if isinstance(variables.get(vr), Real) else None for vr in key]
            if None in setters:
                return super().set_real(vrs, values)  # raises pythonfmu's own error
            self._set_plans[key] = setters
        for set_, value in zip(setters, values):
            set_(value)


def list_outputs(slave, attr: str, outputs: Iterable[tuple[str, str]]) -> None:
    """Register Real outputs whose values are `getattr(slave, attr)[i]`, in `outputs` order
    ((name, doc) pairs); FastRealGetters reads them with one itemgetter."""
    listed = slave.__dict__.setdefault("_listed_outputs", {})
    for i, (name, doc) in enumerate(outputs):
        real_output(slave, name, doc, getter=lambda i=i: getattr(slave, attr)[i])
        listed[len(slave.vars) - 1] = (attr, i)


def guarded(method: Callable) -> Callable:
    """Log any exception with its traceback through the FMU logger, then report failure."""
    @functools.wraps(method)
    def wrapper(self, *args, **kwargs):
        try:
            return method(self, *args, **kwargs)
        except Exception as exc:  # the FMI boundary: nothing may escape unexplained
            self.log(f"{type(exc).__name__}: {exc}\n{traceback.format_exc()}", Fmi2Status.error)
            if method.__name__ == "do_step":
                return False
            raise
    return wrapper
