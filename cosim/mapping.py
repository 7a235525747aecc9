"""Mapping a third-party vehicle FMU onto the vehicle contract (docs/vehicle-contract.md).

Each contract variable is tied to one variable of the FMU by an affine map
    contract = scale * unit * fmu + offset
(for the force/torque inputs the master applies the inverse on the way to the FMU).  A frame
preset supplies the signs and offsets between the FMU's frames and NED / forward-starboard-down;
per-variable `scale`, `offset` and `unit` ("rad", "deg") come on top.

    [vehicles.auv3.mapping]
    frame = "ENU-FLU"            # or "NED-FRD" (default, nothing to convert)
    x = "pos_n"                  # north from the FMU's pos_n
    z = "pos_u"                  # the preset makes it -pos_u
    yaw = { var = "psi_deg", unit = "deg" }   # preset: yaw = pi/2 - psi
    force_x = "thrust"
"""
from __future__ import annotations

import difflib
import math
from dataclasses import dataclass
from typing import Any, Mapping

from fmus.physics.split import CONTRACT_INPUT_NAMES as CONTRACT_INPUTS  # the contract, defined once
from fmus.physics.split import CONTRACT_OUTPUT_NAMES as CONTRACT_OUTPUTS

CONTRACT = CONTRACT_INPUTS + CONTRACT_OUTPUTS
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


@dataclass(frozen=True)
class Mapped:
    contract: str
    variable: str
    scale: float     # contract = scale * fmu + offset
    offset: float

    def inverse(self) -> tuple[float, float]:
        """(scale, offset) of fmu = scale * contract + offset."""
        return 1.0 / self.scale, -self.offset / self.scale


class MappingError(ValueError):
    pass


def parse_mapping(table: Mapping[str, Any], where: str) -> dict[str, Mapped]:
    """Every contract variable, mapped (identity by default: same name, no conversion)."""
    frame = table.get("frame", "NED-FRD")
    if frame not in FRAMES:
        raise MappingError(f"{where}.frame: expected one of {', '.join(FRAMES)}, got {frame!r}")
    out: dict[str, Mapped] = {}
    for key in table:
        if key != "frame" and key not in CONTRACT:
            near = difflib.get_close_matches(key, CONTRACT, n=3)
            raise MappingError(f"{where}.{key}: not a contract variable"
                               + (f"; did you mean {', '.join(near)}?" if near else "")
                               + f" (contract: {', '.join(CONTRACT)})")
    for name in CONTRACT:
        entry = table.get(name, name)
        if isinstance(entry, str):
            entry = {"var": entry}
        if not isinstance(entry, dict) or not isinstance(entry.get("var"), str):
            raise MappingError(f"{where}.{name}: expected a variable name or {{ var = \"...\", scale, offset, unit }}")
        unknown = sorted(set(entry) - {"var", "scale", "offset", "unit"})
        if unknown:
            raise MappingError(f"{where}.{name}: unknown key(s) {', '.join(unknown)} (allowed: var, scale, offset, unit)")
        unit = entry.get("unit", "rad" if name in ("roll", "pitch", "yaw") else None)
        if unit is not None and unit not in UNITS:
            raise MappingError(f"{where}.{name}.unit: expected one of {', '.join(UNITS)}, got {unit!r}")
        scale, offset = entry.get("scale", 1.0), entry.get("offset", 0.0)
        for k, v in (("scale", scale), ("offset", offset)):
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise MappingError(f"{where}.{name}.{k}: expected a number, got {v!r}")
        if scale == 0:
            raise MappingError(f"{where}.{name}.scale: must not be zero")
        sign, frame_offset = FRAMES[frame].get(name, (1.0, 0.0))
        factor = UNITS[unit] if unit else 1.0
        # contract = sign * (scale * factor * fmu + offset) + frame_offset
        out[name] = Mapped(name, entry["var"], sign * scale * factor, sign * offset + frame_offset)
    return out
