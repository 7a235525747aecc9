"""The scenario-level mission tables: `[current]` (the ocean current every vehicle sees) and
`[navigation]` (position fixes instead of the true state), expanded into every vehicle's FMU
parameters (docs/missions.md), as `[fleet]` is expanded into vehicles.

```toml
[current]
speed = 0.2            # m/s
direction = 1.5708     # rad, where the water flows TOWARD, from north, clockwise (here: east)
speed_sigma = 0.02     # m/s, optional: first-order Gauss-Markov speed (0: constant)
direction_sigma = 0.1  # rad, optional: Gauss-Markov direction
tau = 300.0            # s, correlation time of both
seed = 7               # the current's draws (one field: the same for every vehicle)

[navigation]
fix_period = 1.0       # s between position fixes (0: perfect navigation)
fix_sigma = 0.5        # m, noise of each fix per horizontal axis
seed = 3               # each vehicle's nav_seed is derived from it and the vehicle's name
```
The current is uniform in space and the same for every vehicle (one field); the vehicle dynamics see
the water-relative velocity, the controller does not know it. A vehicle with its own dynamics FMU
gets the current only if that FMU is ours (CpfVehicle): a third party's model has no current input.
"""
from __future__ import annotations

import hashlib
from collections.abc import Mapping
from typing import Any

from pydantic import Field

from .errors import ConfigError, validated
from .types import Finite, Integer, Table

SEED_MAX = 2**31 - 1   # an FMI Integer is 32-bit signed


class MissionError(ConfigError):
    """A [current] or [navigation] table that cannot be applied (the message names the key)."""


class CurrentSpec(Table):
    speed: Finite = Field(0.0, ge=0.0, description="m/s, the current's (mean) speed")
    direction: Finite = Field(0.0, description="rad, where the water flows toward, from north, clockwise")
    speed_sigma: Finite = Field(0.0, ge=0.0, description="m/s, Gauss-Markov speed deviation (0: constant)")
    direction_sigma: Finite = Field(0.0, ge=0.0, description="rad, Gauss-Markov direction deviation (0: constant)")
    tau: Finite = Field(600.0, gt=0.0, description="s, Gauss-Markov correlation time")
    seed: Integer = Field(0, ge=0, le=SEED_MAX, description="the current's random draws")


class NavigationSpec(Table):
    fix_period: Finite = Field(ge=0.0, description="s between position fixes (0: perfect navigation)")
    fix_sigma: Finite = Field(0.0, ge=0.0, description="m, noise of each fix per horizontal axis")
    seed: Integer = Field(0, ge=0, le=SEED_MAX, description="each vehicle's nav_seed derives from it")


# Scenario key -> FMU parameter (INTERFACES A).
CURRENT_PARAMS = {"speed": "current_speed", "direction": "current_direction", "speed_sigma": "current_speed_sigma",
                  "direction_sigma": "current_direction_sigma", "tau": "current_tau", "seed": "current_seed"}
NAV_PARAMS = {"fix_period": "nav_fix_period", "fix_sigma": "nav_fix_sigma", "seed": "nav_seed"}
# FMU outputs of the missions, recorded when a scenario uses a mission feature (mission_used).
MISSION_OUTPUTS = ("x_nav", "y_nav", "z_nav", "cross_track", "path_leg", "current_n", "current_e")
# Those of the path follower of a split vehicle (the current is the dynamics FMU's business).
FOLLOWER_MISSION_OUTPUTS = MISSION_OUTPUTS[:5]
_PATH_KEYS = ("path_", "circle_", "leg_", "n_legs", "turn_", "first_turn", "offset_")


def nav_seed(seed: int, vehicle: str) -> int:
    """A vehicle's navigation seed: a function of the scenario's seed and the vehicle's name only
    (not of its place in the file), so adding a vehicle changes no other vehicle's fixes."""
    digest = hashlib.blake2b(f"{seed}:{vehicle}".encode(), digest_size=8).digest()
    return int.from_bytes(digest, "big") % SEED_MAX


def _spec(cls: type[Table], table: Any, where: str) -> Table:
    if not isinstance(table, dict):
        raise MissionError(where, f"expected a table, got {table!r}")
    return validated(cls, table, where, MissionError)


def current_parameters(spec: CurrentSpec) -> dict[str, Any]:
    return {param: getattr(spec, key) for key, param in CURRENT_PARAMS.items()}


def _clash(raw: Mapping, params: Mapping[str, Any], section: str, keys: Mapping[str, str]) -> None:
    """A mission parameter given both by the section and by [vehicle_defaults] is ambiguous."""
    defaults = raw.get("vehicle_defaults")
    if isinstance(defaults, dict):
        back = {param: key for key, param in keys.items()}
        for param in params:
            if param in defaults:
                raise MissionError(f"{section}.{back.get(param, param)}",
                                   f"also given as vehicle_defaults.{param}: give it in one place")


def _apply(name: str, table: dict, current: dict | None, navigation: NavigationSpec | None) -> dict:
    """One vehicle's table with the mission's parameters under its own values."""
    out = dict(table)
    fmu = table.get("vehicle")
    if current is not None:
        if fmu is None:
            out = {**current, **out}
        elif fmu == "CpfVehicle":   # the dynamics FMU sees the water; the follower does not
            params = table.get("vehicle_parameters", {})
            if not isinstance(params, dict):
                raise MissionError(f"vehicles.{name}.vehicle_parameters", f"expected a table, got {params!r}")
            out["vehicle_parameters"] = {**current, **params}
        else:
            raise MissionError("current", f"vehicle {name} flies its own dynamics FMU ({fmu}), which has no "
                                          "current input: only our CpfAuv and CpfVehicle take [current]")
    if navigation is not None:   # the controller's estimate: CpfAuv, or the path follower of a split vehicle
        out = {"nav_fix_period": navigation.fix_period, "nav_fix_sigma": navigation.fix_sigma,
               "nav_seed": nav_seed(navigation.seed, name), **out}
    return out


def expand_mission(raw: dict) -> dict:
    """A scenario's raw tables with [current] and [navigation] turned into every vehicle's FMU
    parameters (after [fleet] is expanded, so every vehicle is there)."""
    if "current" not in raw and "navigation" not in raw:
        return raw
    current = navigation = None
    if "current" in raw:
        current = current_parameters(_spec(CurrentSpec, raw["current"], "current"))  # type: ignore[arg-type]
        _clash(raw, current, "current", CURRENT_PARAMS)
    if "navigation" in raw:
        navigation = _spec(NavigationSpec, raw["navigation"], "navigation")
        _clash(raw, dict.fromkeys(NAV_PARAMS.values()), "navigation", NAV_PARAMS)
    vehicles = raw.get("vehicles", {})
    if not isinstance(vehicles, dict):
        return {k: v for k, v in raw.items() if k not in ("current", "navigation")}   # the scenario check says why
    out_vehicles = {}
    for name, table in vehicles.items():
        if not isinstance(table, dict):
            raise MissionError(f"vehicles.{name}", f"expected a table of FMU parameters, got {table!r}")
        out_vehicles[name] = _apply(name, table, current, navigation)  # type: ignore[arg-type]
    out = {k: v for k, v in raw.items() if k not in ("current", "navigation")}
    out["vehicles"] = out_vehicles
    return out


def _uses(params: Mapping[str, Any]) -> bool:
    for key, value in params.items():
        if key == "path":
            if value != "helix":
                return True
        elif key.startswith(("current_", "nav_")) or key.startswith(_PATH_KEYS):
            return True
    return False


def mission_used(defaults: Mapping[str, Any] | None, vehicles: Mapping[str, Mapping[str, Any]]) -> bool:
    """Whether any vehicle flies a path family other than the helix, in a current, or with a
    navigation estimate: only then are the mission outputs recorded by default (the paper's
    run keeps its columns, byte for byte)."""
    tables = [defaults or {}, *vehicles.values()]
    tables += [t.get("vehicle_parameters") or {} for t in vehicles.values()]
    return any(_uses(t) for t in tables if isinstance(t, Mapping))
