"""A mapping onto the vehicle contract (docs/vehicle-contract.md): one table form, whether it is
a scenario's ``[vehicles.X.mapping]`` or the ``[mapping]`` of a ``cpf check-fmu --map`` file.

    frame = "ENU-FLU"                         # or "NED-FRD" (default, nothing to convert)
    x = "pos_n"                               # contract name = FMU variable
    yaw = { var = "psi_deg", unit = "deg" }   # with scale, offset, unit on top of the preset

contract = sign * (scale * unit * fmu + offset) + frame_offset (cosim/mapping.py applies it).
"""
from __future__ import annotations

import math
from typing import Annotated, Any, Literal

from pydantic import BeforeValidator, Field, create_model

from fmus.contract import CONTRACT_NAMES, CONTRACT_UNITS

from .errors import ConfigError, fail
from .types import Finite, Table, Text, _tagged

# factor to SI of each unit a mapping may name
UNITS = {"rad": 1.0, "deg": math.pi / 180.0, "m": 1.0, "N": 1.0, "N m": 1.0, "m/s": 1.0, "rad/s": 1.0,
         "deg/s": math.pi / 180.0, "km": 1000.0, "kN": 1000.0}

# contract = sign * fmu + offset, per frame preset.  ENU-FLU: east-north-up inertial frame,
# forward-port-up body frame; yaw from east counter-clockwise, pitch positive nose down.
FRAMES: dict[str, dict[str, tuple[float, float]]] = {
    "NED-FRD": {},
    "ENU-FLU": {"z": (-1.0, 0.0), "pitch": (-1.0, 0.0), "yaw": (-1.0, math.pi / 2),
                "v": (-1.0, 0.0), "w": (-1.0, 0.0), "q": (-1.0, 0.0), "r": (-1.0, 0.0),
                "torque_y": (-1.0, 0.0), "torque_z": (-1.0, 0.0)},
}
_ENTRY = 'expected a variable name or { var = "...", scale, offset, unit }'


class Entry(Table):
    """One contract variable: the FMU variable and the conversion."""
    var: Text = Field(description="the FMU's variable")
    scale: Finite = Field(1.0, description="contract = scale * unit * fmu + offset (not zero)")
    offset: Finite = Field(0.0, description="in the contract's unit")
    unit: Literal[tuple(UNITS)] | None = Field(None, description="the FMU variable's unit")  # type: ignore[valid-type]


def _name(value: Any) -> Any:
    if not isinstance(value, str) or not value:
        raise fail(f"{_ENTRY}, got {value!r}")
    return value


VarName = Annotated[str, BeforeValidator(_name)]
EntryOrName = _tagged(lambda v: "~" + ("table" if isinstance(v, dict) and "var" in v else "name"),
                      {"name": VarName, "table": Entry})

MappingTable = create_model(
    "MappingTable", __base__=Table, __doc__="contract variable -> the FMU's variable (identity by default)",
    frame=(Literal[tuple(FRAMES)], Field("NED-FRD", description="frame preset of the FMU")),
    **{name: (EntryOrName | None, Field(None, description=f"contract {name} [{CONTRACT_UNITS[name]}]"))
       for name in CONTRACT_NAMES},
)


def variables(table: Any) -> dict[str, str]:
    """{contract name: FMU variable} of the keys the table gives."""
    out = {}
    for name in CONTRACT_NAMES:
        entry = getattr(table, name)
        if entry is not None:
            out[name] = entry if isinstance(entry, str) else entry.var
    return out


def affine(table: Any, where: str) -> dict[str, tuple[str, float, float]]:
    """Every contract variable: (FMU variable, scale, offset) with contract = scale * fmu + offset."""
    out = {}
    for name in CONTRACT_NAMES:
        entry = getattr(table, name)
        entry = Entry(var=name) if entry is None else (Entry(var=entry) if isinstance(entry, str) else entry)
        if entry.scale == 0:
            raise ConfigError(f"{where}.{name}.scale", "must not be zero")
        unit = entry.unit or ("rad" if name in ("roll", "pitch", "yaw") else None)
        sign, frame_offset = FRAMES[table.frame].get(name, (1.0, 0.0))
        factor = UNITS[unit] if unit else 1.0
        out[name] = (entry.var, sign * entry.scale * factor, sign * entry.offset + frame_offset)
    return out
