"""Path families (fmus/physics/path.py, path_build.py, path_kernels.py): derivatives against
central finite differences (offsets and piece joins included), the geometry the parameters
promise, the compiled kernels against the readable code, closest_gamma, and the closed loop
with the working gains of docs/paths.md (kernels = readable physics with current and navigation)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from fmus.physics import closed_loop as cl
from fmus.physics import path as P
from fmus.physics import path_kernels as PK
from fmus.physics.path_build import pack_path, quarter_turn_advance, turn_radius_for

# The working gains of docs/paths.md (arc-length paths, v_L in m/s).
GAINS = {"v_L": 0.8, "delta1": -1.0, "k_e": 40.0}
LAWN = {"path": "lawnmower", "n_legs": 4, "leg_length": 150.0, "leg_spacing": 50.0, "turn_radius": 25.0,
        "turn_transition": 10.0, "path_x0": 10.0, "path_y0": -5.0, "path_heading": 0.4}
WAYPOINTS = "0,0,0; 60,20,0; 120,-10,5; 180,30,5; 240,0,0"
FAMILIES = {
    "helix": {},
    "line": {"path": "line", "path_heading": 2.0, "path_x0": 3.0, "path_y0": -4.0, "z0": 7.0},
    "line-offset": {"path": "line", "path_heading": -0.7, "offset_cross": -6.0, "offset_along": 4.0},
    "circle": {"path": "circle", "circle_radius": 40.0, "path_heading": 1.0, "circle_direction": -1},
    "circle-offset": {"path": "circle", "circle_radius": 35.0, "offset_cross": 8.0, "offset_along": -3.0},
    "lawnmower": LAWN,
    "lawnmower-offset": {**LAWN, "offset_cross": 12.0, "offset_along": 5.0, "first_turn": -1},
    "lawnmower-tight": {**LAWN, "leg_spacing": 40.0, "turn_radius": 20.0, "turn_transition": 15.0},
    "waypoints": {"path": "waypoints", "path_waypoints": WAYPOINTS},
    "waypoints-2": {"path": "waypoints", "path_waypoints": "5,5,0; 45,35,10"},
}


def fd_worst(pp: np.ndarray, gammas: np.ndarray, h: float = 1e-5) -> list[float]:
    """Largest |central difference of p_d^(j) - p_d^(j+1)|, j = 0, 1, 2, over gammas."""
    worst = [0.0, 0.0, 0.0]
    for g in gammas:
        lo, mid, hi = P.path_point(g - h, pp), P.path_point(g, pp), P.path_point(g + h, pp)
        for j in range(3):
            worst[j] = max(worst[j], float(np.max(np.abs((hi[j] - lo[j]) / (2 * h) - mid[j + 1]))))
    return worst


@pytest.mark.parametrize("name", sorted(FAMILIES))
def test_derivatives_are_the_finite_differences(name) -> None:
    pp = pack_path(FAMILIES[name])
    gammas = np.linspace(-30.0, 900.0, 2801)
    if pp[0] == P.LAWNMOWER:  # every join of pieces, and just either side of it
        joins = P.planar_pieces(pp)[:, P.PS0] - pp[P.PL_ALONG]
        gammas = np.concatenate([gammas, joins, joins - 1e-3, joins + 1e-3])
    worst = fd_worst(pp, gammas)
    # FD truncation ~ h^2 p^(j+3) / 6 (~ h times the jump of the 4th derivative where a difference
    # straddles a join: kappa is C^2, not C^3) and round-off ~ eps |p| / h: under these bounds.
    assert worst[0] < 1e-7 and worst[1] < 1e-7 and worst[2] < 1e-6, worst


def test_plain_arcs_jump_only_in_curvature() -> None:
    """turn_transition = 0: p_d' continuous at the joins, p_d'' jumps by 1/r (why we smooth)."""
    pp = pack_path({**LAWN, "turn_transition": 0.0})
    s0 = P.planar_pieces(pp)[1, P.PS0]  # the first line -> arc join
    before, after = P.path_point(s0 - 1e-9, pp), P.path_point(s0 + 1e-9, pp)
    assert np.max(np.abs(before[1] - after[1])) < 1e-8
    assert np.linalg.norm(after[2] - before[2]) == pytest.approx(1.0 / 25.0, rel=1e-6)
    assert fd_worst(pp, np.linspace(1.0, 140.0, 200))[2] < 1e-6  # smooth inside the pieces


@pytest.mark.parametrize("name", sorted(FAMILIES))
def test_kernels_evaluate_the_paths_as_the_readable_code(name) -> None:
    pp = pack_path(FAMILIES[name])
    for g in np.linspace(-50.0, 1200.0, 701):
        ref = P.path_point(g, pp)
        got = PK.path_eval(g, pp)
        for j in range(4):
            assert np.max(np.abs(np.array(got[j]) - ref[j])) <= 1e-12 * max(1.0, float(np.max(np.abs(ref[j])))), (g, j)
        assert PK.path_leg(g, pp) == P.path_leg(g, pp)
        p = ref[0] + np.array([1.5, -2.0, 0.5])
        assert PK.cross_track(p, got[0], got[1]) == pytest.approx(P.cross_track(p, g, pp), abs=1e-12)


def test_lawnmower_geometry() -> None:
    """Legs of leg_length, leg_spacing apart (to starboard first), |p_d'| = 1, straight after the last."""
    v = {**LAWN, "path_heading": 0.0, "path_x0": 0.0, "path_y0": 0.0}
    pp = pack_path(v)
    pieces = P.planar_pieces(pp)
    legs = pieces[pieces[:, P.PKIND] == P.KIND_LINE]
    legs = legs[legs[:, P.PLEN] == 150.0]
    assert len(legs) == 4
    for i, leg in enumerate(legs):
        assert leg[P.PY0] == pytest.approx(50.0 * i, abs=1e-9)  # east: starboard of north
        assert leg[P.PX0] == pytest.approx(0.0 if i % 2 == 0 else 150.0, abs=1e-9)
        assert math.cos(leg[P.PPSI0]) == pytest.approx(1.0 if i % 2 == 0 else -1.0, abs=1e-12)
        assert P.path_leg(leg[P.PS0] + 75.0, pp) == i
    for g in np.linspace(0.0, pieces[-1, P.PS0] + 100.0, 500):
        assert np.linalg.norm(P.path_point(g, pp)[1]) == pytest.approx(1.0, abs=1e-12)
    end = P.path_point(pieces[-1, P.PS0] + 500.0, pp)[0]
    assert end[0] == pytest.approx(-350.0, abs=1e-6) and end[1] == pytest.approx(150.0, abs=1e-6)
    # port first: the legs go west of the first
    assert P.path_point(pieces[-1, P.PS0], pack_path({**v, "first_turn": -1}))[0][1] == pytest.approx(-150.0)


def test_lawnmower_turns_fit_the_spacing() -> None:
    """With transitions, a U-turn of radius r needs a little more than 2 r: the arc tightens."""
    assert turn_radius_for(61.0, 25.0, 10.0) == 25.0  # a quarter turn advances ~ r + L / 2 = 30.07 m
    r = turn_radius_for(50.0, 25.0, 10.0)
    assert 19.0 < r < 25.0 and 2.0 * quarter_turn_advance(r, 10.0) == pytest.approx(50.0, abs=1e-9)
    pp = pack_path({**LAWN, "path_heading": 0.0, "path_x0": 0.0, "path_y0": 0.0})
    second = P.planar_pieces(pp)[P.planar_pieces(pp)[:, P.PLEG] == 1][0]
    assert second[P.PY0] == pytest.approx(50.0, abs=1e-9)
    with pytest.raises(ValueError, match="leg_spacing"):
        pack_path({**LAWN, "leg_spacing": 49.0})


def test_circle_and_line_geometry() -> None:
    pp = pack_path({"path": "circle", "circle_radius": 30.0, "path_x0": 5.0, "path_y0": 6.0, "path_heading": 0.0})
    p0, d0, dd0, _ = P.path_point(0.0, pp)
    assert p0[:2] == pytest.approx([35.0, 6.0]) and d0[:2] == pytest.approx([0.0, 1.0])  # north of the centre, going east
    assert dd0[:2] == pytest.approx([-1 / 30.0, 0.0])  # toward the centre: turning to starboard
    for g in np.linspace(0.0, 500.0, 50):
        assert np.hypot(*(P.path_point(g, pp)[0][:2] - [5.0, 6.0])) == pytest.approx(30.0, abs=1e-9)
    pp = pack_path({"path": "line", "path_heading": math.pi / 2, "offset_cross": 3.0, "offset_along": 2.0})
    assert P.path_point(0.0, pp)[0] == pytest.approx([-3.0, 2.0, 0.0], abs=1e-12)  # east-going: starboard is south


def test_waypoint_spline_passes_through_the_points() -> None:
    pts = np.array([[float(c) for c in r.split(",")] for r in WAYPOINTS.split(";")])
    pp = pack_path({"path": "waypoints", "path_waypoints": WAYPOINTS})
    chord = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))])
    for s, p in zip(chord, pts):
        assert P.path_point(s, pp)[0] == pytest.approx(p, abs=1e-9)
    beyond = P.path_point(chord[-1] + 10.0, pp)
    end = P.path_point(chord[-1], pp)
    assert beyond[0] == pytest.approx(end[0] + 10.0 * end[1]) and np.max(np.abs(end[2])) < 1e-12  # C^2 join
    assert [P.path_leg(s + 1.0, pp) for s in chord[:-1]] == [0.0, 1.0, 2.0, 3.0]


@pytest.mark.parametrize("bad", ["", "1,2,3", "1,2; 3,4", "a,b,c; 1,2,3", "0,0,0; 0,0,0", "1,2,nan; 3,4,5"])
def test_bad_waypoints_are_refused(bad) -> None:
    with pytest.raises(ValueError, match="path_waypoints"):
        pack_path({"path": "waypoints", "path_waypoints": bad})


def test_unknown_family_is_refused() -> None:
    with pytest.raises(ValueError, match="path: expected one of"):
        pack_path({"path": "spiral"})


@pytest.mark.parametrize("name", ["line-offset", "circle", "lawnmower", "lawnmower-offset", "waypoints"])
def test_closest_gamma_is_the_nearest_point(name) -> None:
    pp = pack_path(FAMILIES[name])
    rng = np.random.default_rng(3)
    for g_true in (5.0, 123.0, 333.0):
        p = P.path_point(g_true, pp)[0] + rng.normal(0.0, 2.0, 3) * [1, 1, 0]
        g = P.closest_gamma(p, pp)
        grid = np.linspace(-100.0, 1200.0, 26001)
        best = min(float(np.sum((P.path_point(x, pp)[0] - p) ** 2)) for x in grid)
        assert float(np.sum((P.path_point(g, pp)[0] - p) ** 2)) <= best + 1e-9
        assert abs(float((P.path_point(g, pp)[0] - p) @ P.path_point(g, pp)[1])) < 1e-8  # a foot point


def start_on(params: dict, back: float = 3.0) -> dict:
    """Initial state `back` m behind p_d(0), heading along the path at v_L (docs/paths.md)."""
    pp = pack_path({k: v for k, v in params.items() if k in P_KEYS})
    pd, pd1, _, _ = P.path_point(0.0, pp)
    yaw = math.atan2(pd1[1], pd1[0])
    return {**params, "init_x": pd[0] - back * math.cos(yaw), "init_y": pd[1] - back * math.sin(yaw),
            "init_z": pd[2], "init_yaw": yaw, "init_u": params.get("v_L", 0.5)}


P_KEYS = {"path", "path_x0", "path_y0", "path_heading", "circle_radius", "circle_direction", "leg_length", "leg_spacing",
          "n_legs", "turn_radius", "turn_transition", "first_turn", "offset_along", "offset_cross", "path_waypoints", "z0"}


@pytest.mark.parametrize("name, extra", [
    ("line-offset", {"current_speed": 0.2, "current_direction": 1.0, "nav_fix_period": 1.0, "nav_fix_sigma": 0.5}),
    ("lawnmower-offset", {"current_speed": 0.2, "current_speed_sigma": 0.05, "current_direction_sigma": 0.2,
                          "current_tau": 60.0, "nav_fix_period": 2.0, "nav_fix_sigma": 0.3, "pf_type": 1}),
    ("circle", {"current_speed": 0.1}),
    ("waypoints", {"nav_fix_period": 1.0, "nav_fix_sigma": 0.3, "nav_seed": 4}),
    ("helix", {"current_speed": 0.05, "current_direction": 2.0, "nav_fix_period": 1.0, "nav_fix_sigma": 0.2,
               "v_L": 0.5, "delta1": -0.3, "k_e": 20.0}),
])
def test_closed_loop_kernels_are_the_readable_code_with_current_and_navigation(name, extra, monkeypatch) -> None:
    setup = cl.auv_setup(start_on({**FAMILIES[name], **GAINS, **extra}))
    assert setup.mission and setup.y0.shape[0] == cl.N_CLOSED + cl.N_MISSION
    y_k = y_p = setup.y0
    worst = 0.0
    for k in range(60):
        y_k, out_k = cl.advance(y_k, 0.8, 0.1, setup)
        with monkeypatch.context() as m:
            m.setattr(cl, "JIT_ENABLED", False)
            y_p, out_p = cl.advance(y_p, 0.8, 0.1, setup)
        for a, b in ((y_k, y_p), (out_k, out_p)):
            a, b = np.asarray(a), np.asarray(b)
            worst = max(worst, float(np.max(np.abs(a - b) / np.maximum(1.0, np.abs(b)))))
    assert worst < 1e-12
    assert np.linalg.norm(y_k[0:3] - setup.y0[0:3]) > 0.5  # it flew (6 s)


@pytest.mark.parametrize("name", ["line", "circle", "lawnmower", "lawnmower-offset", "waypoints"])
def test_working_gains_follow_every_family(name) -> None:
    """docs/paths.md's gains: after 60 s the PF error sits at the designed trailing distance
    |M delta| / k_e = 0.785 m and the cross-track error under 0.15 m, in still water."""
    params = {**FAMILIES[name], **GAINS}
    if name == "line":
        params["path_heading"] = 0.3
    setup = cl.auv_setup(start_on(params))
    y, e, ct = setup.y0, [], []
    names = cl.OUTPUT_NAMES
    for k in range(3000):  # 300 s: a lawnmower's first turn and more
        y, out = cl.advance(y, 0.8, 0.1, setup)
        if k >= 600:
            e.append(out[names.index("e_norm")])
            ct.append(abs(out[names.index("cross_track")]))
    trailing = 31.41 * 1.0 / 40.0  # m1 |delta1| / k_e (m1 = m - X_udot)
    assert max(e) == pytest.approx(trailing, abs=0.01) and max(ct) < 0.15, (max(e), max(ct))
    assert out[names.index("u")] == pytest.approx(0.8 * np.linalg.norm(P.path_point(y[13], setup.path)[1]), abs=0.05)


@pytest.mark.parametrize("name", sorted(FAMILIES))
def test_true_errors_kernel_is_the_readable_one(name) -> None:
    """CpfPathFollower's true PF error, cross-track error and leg (split.true_errors)."""
    from fmus.physics import kernels as K
    from fmus.physics import split
    from fmus.physics.vehicle import euler_to_quat
    pp = pack_path(FAMILIES[name])
    rng = np.random.default_rng(5)
    for g in np.linspace(-20.0, 800.0, 41):
        x = np.zeros(13)
        x[0:3] = P.path_point(g, pp)[0] + rng.normal(0.0, 3.0, 3)
        x[3:7] = euler_to_quat(*rng.normal(0.0, 0.3, 3))
        got, ref = K.true_errors(x, g, pp), split.true_errors_py(x, g, pp)
        assert np.max(np.abs(got - np.array(ref))) < 1e-12
        assert ref[3] == pytest.approx(P.cross_track(x[0:3], g, pp))
