"""Small helpers shared by the pythonfmu slave classes (bundled into every FMU).

- Declarative registration of parameters from the physics ParamSpec tables.
- Outputs declared with initial=exact (fmpy validate rejects pythonfmu's default).
- Exceptions inside FMU calls reach a master only as "fatal, unknown error": `guarded`
  logs the traceback through the FMU logger first, so the master can show it.
"""
from __future__ import annotations

import functools
import traceback
from typing import Callable, Iterable

from pythonfmu import Boolean, Fmi2Causality, Fmi2Initial, Fmi2Variability, Integer, Real
from pythonfmu.enums import Fmi2Status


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


def real_output(slave, name: str, doc: str, getter: Callable[[], float] | None = None) -> None:
    if getter is None:
        setattr(slave, name, 0.0)
    slave.register_variable(Real(name, causality=Fmi2Causality.output,
                                 variability=Fmi2Variability.continuous,
                                 initial=Fmi2Initial.exact, description=doc, getter=getter))


class FastRealGetters:
    """Mixin: fmi2GetReal through a value-reference -> getter table.

    pythonfmu's get_real does an isinstance check and attribute lookups per variable;
    masters read every output every step, so this is the FMU's hot path.
    """

    def get_real(self, vrs):
        table = self.__dict__.get("_real_getters")
        if table is None:
            table = self._real_getters = {vr: v.getter for vr, v in self.vars.items() if isinstance(v, Real)}
        try:
            return [table[vr]() for vr in vrs]
        except KeyError:
            return super().get_real(vrs)  # raises pythonfmu's own TypeError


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
