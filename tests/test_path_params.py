"""Domains of the path, current and navigation parameters (cosim/config/params.py): a bad value
is a ConfigError naming the key, before any FMU runs (checked against CpfAuv's variables as
the FMU declares them, without building it)."""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import pytest

from cosim.config.errors import ConfigError
from cosim.config.params import check_params
from cosim.fmi.description import Variable
from fmus.physics import closed_loop as cl
from fmus.physics import environment as env
from fmus.physics import params as P


@dataclass(frozen=True)
class FakeModel:
    variables: dict
    model_identifier: str = "CpfAuv"
    path: Path = Path("CpfAuv.fmu")


def auv_model() -> FakeModel:
    kinds = {n: ("String" if isinstance(d, str) else "Integer") for n, d in cl.MISSION_DEFAULTS.items()
             if not isinstance(d, float)}
    names = {s.name: s.default for s in P.PATH_PARAMS + env.CURRENT_PARAMS + env.NAV_PARAMS}
    names.update({n: d for n, d in cl.MISSION_DEFAULTS.items()})
    variables = {n: Variable(n, i, kinds.get(n, "Real"), "parameter", "fixed", str(d), "")
                 for i, (n, d) in enumerate(names.items())}
    return FakeModel(variables)


GOOD = [
    {"path": "lawnmower", "n_legs": 3, "leg_spacing": 60.0, "turn_radius": 30.0, "first_turn": -1},
    {"path": "waypoints", "path_waypoints": "0,0,0; 10,5,2; 30,0,2"},
    {"path": "circle", "circle_radius": 40.0, "circle_direction": -1},
    {"current_speed": 0.2, "current_speed_sigma": 0.05, "current_tau": 300.0, "current_seed": 3},
    {"nav_fix_period": 1.0, "nav_fix_sigma": 0.5, "nav_seed": 2},
]
BAD = [
    ({"path": "spiral"}, "path", "expected one of"),
    ({"path": "lawnmower", "n_legs": 0}, "n_legs", "at least one leg"),
    ({"path": "lawnmower", "leg_spacing": 40.0, "turn_radius": 25.0}, "leg_spacing", ">= 2 turn_radius = 50"),
    ({"circle_direction": 0}, "circle_direction", "expected one of [1, -1]"),
    ({"first_turn": 2}, "first_turn", "expected one of"),
    ({"circle_radius": 0.0}, "circle_radius", "positive radius"),
    ({"turn_transition": -1.0}, "turn_transition", ">= 0"),
    ({"path": "waypoints"}, "path_waypoints", "at least 2 points"),
    ({"path": "waypoints", "path_waypoints": "1,2; 3,4"}, "path_waypoints", "x,y,z"),
    ({"path_waypoints": "0,0,0"}, "path_waypoints", "at least 2"),
    ({"current_tau": 0.0}, "current_tau", "correlation time"),
    ({"current_speed_sigma": -0.1}, "current_speed_sigma", "standard deviation"),
    ({"nav_fix_period": -1.0}, "nav_fix_period", "period"),
    ({"nav_fix_sigma": -0.5}, "nav_fix_sigma", "standard deviation"),
]


@pytest.mark.parametrize("table", GOOD)
def test_good_values_pass(table) -> None:
    check_params("vehicles.auv1", table, auv_model())
    cl.auv_setup(table)  # and the FMU's setup takes them


@pytest.mark.parametrize("table, key, what", BAD)
def test_bad_values_name_the_key(table, key, what) -> None:
    with pytest.raises(ConfigError) as info:
        check_params("vehicles.auv1", table, auv_model())
    assert f"vehicles.auv1.{key}" in str(info.value) and what in str(info.value)
