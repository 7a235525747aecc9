"""FMU parameters given in a scenario, checked against the FMU's model description before the
run: the name (nearest names offered), the declared type, and for our own FMUs the domains their
setup code enforces (fmus/physics/closed_loop.py), so a bad value is a config error naming the
key instead of an FMU failure at initialisation."""
from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from typing import Any

from .errors import ConfigError, did_you_mean

OUR_FMUS = ("CpfAuv", "CpfPathFollower", "CpfVehicle")


def _number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


_TYPES: dict[str, Callable[[Any], bool]] = {
    "Real": lambda v: _number(v) and math.isfinite(v),
    "Float64": lambda v: _number(v) and math.isfinite(v),
    "Float32": lambda v: _number(v) and math.isfinite(v),
    "Integer": lambda v: isinstance(v, int) and not isinstance(v, bool),
    "Int32": lambda v: isinstance(v, int) and not isinstance(v, bool),
    "Boolean": lambda v: isinstance(v, bool),
    "String": lambda v: isinstance(v, str),
}


def _pf_type(value: Any, step: float | None) -> str | None:
    return None if value in (1, 2) else f"expected 1 (Type I) or 2 (Type II), got {value!r}"


def _internal_step(value: Any, step: float | None) -> str | None:
    # The largest RK4 sub-step: the FMU takes ceil(h / internal_step) equal sub-steps of h
    # (fmus/physics/closed_loop.py: sub_steps), so it need not divide h; it must be > 0.
    return None if value > 0 else f"expected a positive RK4 sub-step in s, got {value!r}"


# Domains of our own FMUs' parameters beyond their declared type.
DOMAINS: dict[str, Callable[[Any, float | None], str | None]] = {
    "pf_type": _pf_type, "internal_step": _internal_step,
}


def check_params(where: str, table: Mapping[str, Any], model: Any, step: float | None = None) -> None:
    """Every key of ``table`` a parameter of ``model`` (a ModelInfo) with a value of its type."""
    params = {n: v for n, v in model.variables.items() if v.causality == "parameter"}
    ours = model.model_identifier in OUR_FMUS
    for key, value in table.items():
        if key not in params:
            raise ConfigError(f"{where}.{key}", f"not a parameter of {model.path.name}{did_you_mean(key, params)}")
        expected = params[key].type
        if not _TYPES.get(expected, lambda v: True)(value):
            finite = " (finite)" if _number(value) else ""
            raise ConfigError(f"{where}.{key}", f"expected {expected}{finite}, got {type(value).__name__} {value!r}")
        problem = DOMAINS[key](value, step) if ours and key in DOMAINS else None
        if problem:
            raise ConfigError(f"{where}.{key}", problem)
