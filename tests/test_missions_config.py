"""Mission configuration without FMUs: the planar fleet families (offsets, starts, names, graphs),
[current] and [navigation] expanded into every vehicle's FMU parameters, their errors naming the key."""
from __future__ import annotations

import math

import pytest

from cosim.config.errors import ScenarioError
from cosim.config.fleet import FleetError, expand_fleet
from cosim.config.mission import MissionError, expand_mission, mission_used, nav_seed
from cosim.config.scenario import read_scenario


def _vehicles(fleet: dict, **raw) -> dict:
    return expand_fleet({"fleet": fleet, **raw})["vehicles"]


def _starboard(psi: float) -> tuple[float, float]:
    return -math.sin(psi), math.cos(psi)


def test_parallel_lines_are_a_line_abreast_formation_centred_on_the_reference_line():
    heading = 0.3
    vs = _vehicles({"n": 5, "paths": "lines", "spacing": 8.0, "heading": heading, "x0": 10.0, "y0": -4.0})
    assert list(vs) == ["auv1", "auv2", "auv3", "auv4", "auv5"]
    assert [v["offset_cross"] for v in vs.values()] == [-16.0, -8.0, 0.0, 8.0, 16.0]
    assert all(v["path"] == "line" and v["offset_along"] == 0.0 and v["path_heading"] == heading
               and (v["path_x0"], v["path_y0"]) == (10.0, -4.0) for v in vs.values())
    nx, ny = _starboard(heading)
    tx, ty = math.cos(heading), math.sin(heading)
    for v, behind in zip(vs.values(), (5.0, 9.0, 13.0, 17.0, 5.0)):   # behind, 3 m to starboard of its own line
        dx, dy = v["init_x"] - (10.0 + v["offset_cross"] * nx), v["init_y"] - (-4.0 + v["offset_cross"] * ny)
        assert dx * tx + dy * ty == pytest.approx(-behind) and dx * nx + dy * ny == pytest.approx(3.0)
        assert v["init_yaw"] == pytest.approx(heading) and v["init_z"] == v["z0"] + 2.0 == 12.0


def test_planar_fleets_start_moving_at_the_formation_speed():
    vs = expand_fleet({"fleet": {"n": 2, "paths": "lines"}, "coordination": {"v_L": 0.8}})["vehicles"]
    assert [v["init_u"] for v in vs.values()] == [0.8, 0.8]
    assert "init_u" not in _vehicles({"n": 2, "paths": "lines"})["auv1"]   # no speed given: at rest
    assert "init_u" not in expand_fleet({"fleet": {"n": 2}, "coordination": {"v_L": 0.5}})["vehicles"]["auv1"]


def test_nested_circles_are_concentric_and_start_near_their_own_circle():
    vs = _vehicles({"n": 3, "paths": "circles", "radius": 40.0, "spacing": 10.0, "direction": 1, "heading": 0.0})
    radii = []
    for v in vs.values():
        assert v["path"] == "circle" and v["circle_radius"] == 40.0 and v["circle_direction"] == 1
        # cross is to starboard; turning to starboard (clockwise) the circle's radius is R - cross
        radii.append(40.0 - v["offset_cross"])
        # the point at gamma = 0 is due north of the centre; clockwise seen from above it heads east
        assert v["init_yaw"] == pytest.approx(math.pi / 2)
    for v, behind, r in zip(vs.values(), (5.0, 9.0, 13.0), radii):
        assert math.hypot(v["init_x"], v["init_y"]) == pytest.approx(math.hypot(r - 3.0, behind))
    assert radii == [50.0, 40.0, 30.0]


def test_a_circle_offset_through_the_centre_is_rejected():
    with pytest.raises(FleetError, match=r"fleet\.radius"):
        _vehicles({"n": 3, "paths": "circles", "radius": 8.0, "spacing": 10.0})


def test_a_lawnmower_survey_is_one_line_and_gets_its_geometry():
    vs = _vehicles({"n": 4, "paths": "lawnmower", "spacing": 10.0})
    v = vs["auv1"]
    assert v["path"] == "lawnmower" and v["leg_spacing"] == 40.0 and v["turn_radius"] == 20.0   # the defaults
    assert v["n_legs"] == 4 and v["leg_length"] == 200.0 and v["first_turn"] == 1 and "turn_transition" not in v
    assert [x["offset_cross"] for x in vs.values()] == [-15.0, -5.0, 5.0, 15.0]


def test_explicit_offsets_make_any_formation_and_must_match_n():
    vs = _vehicles({"n": 3, "paths": "lines", "offsets": [[0.0, 0.0], [-10.0, -10.0], [-10.0, 10.0]]})
    assert [(v["offset_along"], v["offset_cross"]) for v in vs.values()] == [(0.0, 0.0), (-10.0, -10.0), (-10.0, 10.0)]
    assert vs["auv2"]["init_x"] == pytest.approx(-19.0) and vs["auv2"]["init_y"] == pytest.approx(-7.0)
    with pytest.raises(FleetError, match=r"fleet\.offsets: 3 offsets for fleet\.n = 4"):
        _vehicles({"n": 4, "paths": "lines", "offsets": [[0.0, 0.0]] * 3})


@pytest.mark.parametrize("fleet, key", [
    ({"n": 3, "paths": "helices", "spacing": 5.0}, "fleet.spacing: not a key of paths = 'helices'"),
    ({"n": 3, "paths": "lines", "leg_length": 5.0}, "fleet.leg_length: not a key of paths = 'lines' .*lawnmower"),
    ({"n": 3, "paths": "spirals"}, "fleet.paths"),
    ({"n": 3, "paths": "lines", "offsets": [[0.0]] * 3}, r"fleet.offsets\[0\]"),
    ({"n": 3, "paths": "circles", "direction": 2}, "fleet.direction"),
    ({"n": 4, "paths": "lawnmower", "spacing": 10.0, "turn_radius": 15.0}, "fleet.turn_radius"),
    ({"n": 2, "paths": "lawnmower", "leg_spacing": 20.0, "turn_radius": 15.0}, "fleet.leg_spacing"),
    ({"n": 2, "paths": "lawnmower", "spacing": -1.0}, "fleet.spacing"),
])
def test_bad_planar_fleets_name_the_key(fleet, key):
    with pytest.raises(FleetError, match=key.replace(".", r"\.").replace(r"\.*", ".*")):
        expand_fleet({"fleet": fleet})


def test_helices_expand_as_before_and_graphs_work_for_every_family():
    vs = _vehicles({"n": 2})
    assert vs == {"auv1": {"z0": -12.0, "init_x": 5.0, "init_y": -8.0, "init_z": -8.0},
                  "auv2": {"z0": -9.0, "init_x": 5.5, "init_y": -10.0, "init_z": -5.0}}
    for paths in ("lines", "circles", "lawnmower"):
        out = expand_fleet({"fleet": {"n": 4, "paths": paths, "graph": "ring", "spacing": 5.0}})
        assert out["network"]["topology"] == [["auv1", "auv2"], ["auv2", "auv3"], ["auv3", "auv4"], ["auv1", "auv4"]]


def test_a_split_vehicle_of_a_fleet_takes_its_start_from_its_own_fmu():
    vs = _vehicles({"n": 2, "paths": "lines"},
                   vehicles={"auv1": {"vehicle": "CpfVehicle"}, "auv2": {"vehicle": "example:CVehicleCS",
                                                                          "vehicle_parameters": {"pos_n0": 1.0}}})
    assert not any(k.startswith("init_") for k in vs["auv1"]) and not any(k.startswith("init_") for k in vs["auv2"])
    assert vs["auv1"]["vehicle_parameters"]["init_yaw"] == 0.0 and vs["auv1"]["offset_cross"] == -5.0
    assert vs["auv2"]["vehicle_parameters"] == {"pos_n0": 1.0} and vs["auv2"]["path"] == "line"


def test_current_and_navigation_reach_every_vehicle_with_seeds_derived_per_vehicle():
    raw = expand_fleet({"fleet": {"n": 3, "paths": "lines"}, "vehicles": {"auv3": {"vehicle": "CpfVehicle"}}})
    raw["current"] = {"speed": 0.2, "direction": 1.0, "speed_sigma": 0.01, "tau": 100.0, "seed": 4}
    raw["navigation"] = {"fix_period": 1.0, "fix_sigma": 0.5, "seed": 9}
    out = expand_mission(raw)
    assert "current" not in out and "navigation" not in out
    current = {"current_speed": 0.2, "current_direction": 1.0, "current_speed_sigma": 0.01,
               "current_direction_sigma": 0.0, "current_tau": 100.0, "current_seed": 4}
    for name in ("auv1", "auv2"):
        assert {k: out["vehicles"][name][k] for k in current} == current
    # a split vehicle: our dynamics FMU sees the current, its path follower navigates
    assert {k: out["vehicles"]["auv3"]["vehicle_parameters"][k] for k in current} == current
    assert not any(k.startswith("current_") for k in out["vehicles"]["auv3"])
    seeds = [out["vehicles"][n]["nav_seed"] for n in ("auv1", "auv2", "auv3")]
    assert len(set(seeds)) == 3 and seeds == [nav_seed(9, n) for n in ("auv1", "auv2", "auv3")]
    assert all(0 <= s < 2**31 for s in seeds) and nav_seed(9, "auv1") != nav_seed(10, "auv1")
    assert all(out["vehicles"][n]["nav_fix_period"] == 1.0 and out["vehicles"][n]["nav_fix_sigma"] == 0.5
               for n in ("auv1", "auv2", "auv3"))
    assert mission_used(None, out["vehicles"]) and not mission_used({"c1": 20.0}, {"a": {"z0": 1.0, "path": "helix"}})


@pytest.mark.parametrize("raw, key", [
    ({"current": {"speed": -0.1}}, "current.speed"),
    ({"current": {"sped": 0.1}}, "current.sped: unknown key.*speed"),
    ({"current": {"speed": "fast"}}, "current.speed"),
    ({"current": {"tau": 0.0}}, "current.tau"),
    ({"current": 0.2}, "current: expected a table"),
    ({"navigation": {"fix_sigma": 1.0}}, "navigation.fix_period: required"),
    ({"navigation": {"fix_period": 1.0, "seed": -1}}, "navigation.seed"),
    ({"navigation": {"fix_period": 1.0, "sigma": 1.0}}, "navigation.sigma: unknown key"),
    ({"current": {"speed": 0.1}, "vehicle_defaults": {"current_speed": 0.1}}, "current.speed: also given"),
    ({"current": {"speed": 0.1}, "vehicles": {"a": {"vehicle": "example:CVehicleCS"}}}, "current: vehicle a"),
])
def test_bad_mission_tables_name_the_key(raw, key):
    with pytest.raises(MissionError, match=key.replace(".", r"\.").replace(r"\.*", ".*")):
        expand_mission({"vehicles": {"a": {}}, **raw})


SURVEY = """
[run]
stop_time = 20.0
step = 0.1
[coordination]
k = 0.1
v_L = 1.0
[fleet]
n = 4
paths = "lawnmower"
[current]
speed = 0.2
[navigation]
fix_period = 1.0
"""


@pytest.mark.parametrize("paths", ["helices", "lines", "circles", "lawnmower"])
def test_fleet_n_can_be_set_for_every_family(tmp_path, paths):
    path = tmp_path / "survey.toml"
    path.write_text(SURVEY)
    cfg, raw = read_scenario(path, ["fleet.n=10", f'fleet.paths="{paths}"'])
    assert list(raw["vehicles"]) == [f"auv{i}" for i in range(1, 11)] and len(raw["network"]["topology"]) == 9
    assert all(v["current_speed"] == 0.2 and v["nav_fix_period"] == 1.0 for v in raw["vehicles"].values())
    assert cfg.vehicles["auv10"].parameters["nav_seed"] == nav_seed(0, "auv10")


def test_a_bad_mission_table_names_the_file_and_key(tmp_path):
    path = tmp_path / "survey.toml"
    path.write_text(SURVEY)
    with pytest.raises(ScenarioError, match=r"survey\.toml: navigation\.fix_sigma"):
        read_scenario(path, ["navigation.fix_sigma=-1.0"])


# The surveys give their turn radius, so it caps the formation's width (a 10-vehicle survey: leave
# leg_spacing and turn_radius to their defaults, which grow with n); the others take any n.
@pytest.mark.parametrize("name, sizes", [("survey-lawnmower", (3, 6)), ("survey-c-vehicle", (3, 4)),
                                         ("parallel-lines", (3, 10, 30)), ("nested-circles", (3, 9))])
def test_fleet_n_is_a_sweep_axis_of_every_mission_scenario(name, sizes):
    """`cpf sweep` checks every case with check_scenario before running any."""
    from cosim.scenario import check_scenario
    from tests.conftest import ROOT
    for n in sizes:
        cfg = check_scenario(ROOT / "scenarios" / f"{name}.toml", [f"fleet.n={n}"])
        assert len(cfg.vehicles) == n and len(cfg.network.topology) >= n - 1
    if name != "parallel-lines":   # turns and circles: the innermost radius would be <= 0
        with pytest.raises(ScenarioError, match=r"fleet\.(turn_radius|radius)"):
            check_scenario(ROOT / "scenarios" / f"{name}.toml", [f"fleet.n={sizes[-1] + 2}"])
