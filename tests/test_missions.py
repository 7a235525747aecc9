"""Missions through the real FMUs (slow): a lawnmower survey in formation, the PF error ball against
the current speed, noisy navigation seeded and reproducible, a third-party vehicle on a survey."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

# A short survey: 2 legs of 100 m and one turn (~300 m of reference path at 0.48 m/s).
SHORT_SURVEY = ("--set", "fleet.leg_length=100.0", "--set", "fleet.n_legs=2", "--set", "run.stop_time=600.0")
# The bound on the cross-track error after the transient (200 s) on the survey in a 0.2 m/s cross
# current with 0.5 m fixes at 1 Hz: the current alone holds each vehicle ~1.4 m downstream of its
# path on a leg (the ISS ball, measured in test_the_pf_error_ball_grows_with_the_current_speed),
# the fixes' noise adds ~0.5 m, the turns ~0.5 m (the full survey's worst: 2.5 m, docs/missions.md).
SURVEY_CROSS_TRACK_BOUND = 3.0   # m


@pytest.fixture(scope="module")
def survey(cpf, tmp_path_factory):
    run = cpf("run", "scenarios/survey-lawnmower.toml", *SHORT_SURVEY, "--no-plots",
              out=tmp_path_factory.mktemp("survey"))
    assert run.returncode == 0, run.stderr
    return run


def test_the_formation_holds_on_a_lawnmower_survey(survey):
    s, r = survey.summary, survey.results()
    vehicles = ["auv1", "auv2", "auv3", "auv4"]
    m = s["mission"]
    assert set(m["max_cross_track_after_transient"]) == set(vehicles)
    assert max(m["max_cross_track_after_transient"].values()) < SURVEY_CROSS_TRACK_BOUND
    assert m["max_along_spread_after_transient"] < 0.5        # m of reference path: abreast
    # Coordination: the staggered starts (5 to 17 m behind) give gamma errors of metres that decay.
    g = np.array([r[f"{v}.gamma"] for v in vehicles])
    spread = g.max(axis=0) - g.min(axis=0)
    assert spread[0] > 5.0 and spread[-1] < 1e-3 * spread[0]
    assert s["max_final_coordination_error"] < 1e-2
    # Every vehicle went round the turn: legs 0 and 1 (and the turn between) were flown.
    assert all(set(np.unique(r[f"{v}.path_leg"])) >= {0.0, 1.0} for v in vehicles)
    # The mission outputs are recorded for a mission: navigation estimate, current, cross-track.
    assert np.allclose(r["auv1.current_e"], 0.2) and np.allclose(r["auv1.current_n"], 0.0, atol=1e-12)


def _cross_track_after(cpf, tmp_path, speed: float, *more: str) -> float:
    run = cpf("run", "scenarios/parallel-lines.toml", "--set", "fleet.n=2", "--set", "run.stop_time=300.0",
              "--set", "run.transient=150.0", "--set", "current.speed=" + repr(speed),
              "--set", "current.direction=2.356194490192345", "--no-plots", *more, out=tmp_path / f"c{speed}")
    assert run.returncode == 0, run.stderr
    if more:   # --animate: the run folder's animation.gif, its 3001 rows decimated to at most 200 frames
        from PIL import Image

        from cosim.animate import kept_rows
        with Image.open(run.out / "animation.gif") as gif:
            assert gif.n_frames == len(kept_rows(3001, math.ceil(3000 / 199))) == 189
    return max(run.summary["mission"]["max_cross_track_after_transient"].values())


def test_the_pf_error_ball_grows_with_the_current_speed(cpf, tmp_path):
    """A current across the lines (they head north-east, the water flows south-east): the controller
    does not know it, and the PF error settles to a ball that grows with the current's speed."""
    balls = [_cross_track_after(cpf, tmp_path, 0.0, "--animate")] + [_cross_track_after(cpf, tmp_path, c)
                                                                     for c in (0.1, 0.2)]
    assert balls[0] < 1e-6                         # still water: on the line
    assert 0.1 < balls[1] < balls[2] < 10.0        # bounded, and growing with the current
    assert balls[2] / balls[1] == pytest.approx(2.0, rel=0.25)   # about linear (ISS: a gain)


def _survey_with_nav(cpf, tmp_path, name: str, *sets: str):
    # 300 s on the first leg (made 300 m long), in still water: dead reckoning is exact between the fixes
    run = cpf("run", "scenarios/survey-lawnmower.toml", "--set", "run.stop_time=300.0", "--set", "fleet.leg_length=300.0",
              "--set", "current.speed=0.0", *sets, "--no-plots", out=tmp_path / name)
    assert run.returncode == 0, run.stderr
    return run


def test_noisy_navigation_is_seeded_and_changes_the_errors_by_what_the_noise_explains(cpf, tmp_path):
    sigma = 0.5
    a = _survey_with_nav(cpf, tmp_path, "a")
    b = _survey_with_nav(cpf, tmp_path, "b")
    c = _survey_with_nav(cpf, tmp_path, "c", "--set", "navigation.seed=2")
    exact = _survey_with_nav(cpf, tmp_path, "exact", "--set", "navigation.fix_period=0.0")
    assert (a.out / "results.csv").read_bytes() == (b.out / "results.csv").read_bytes()
    assert (a.out / "results.csv").read_bytes() != (c.out / "results.csv").read_bytes()
    # The estimate's horizontal error: a fix every second, noise sigma per axis, dead reckoning
    # (still water: exact between fixes) -> an RMS of sigma sqrt(2).
    for run in (a, c):
        for v, rms in run.summary["mission"]["navigation_error_rms"].items():
            assert rms == pytest.approx(sigma * math.sqrt(2), rel=0.15), v
    assert all(x == 0.0 for x in exact.summary["mission"]["navigation_error_rms"].values())
    # The controller steers on the estimate: the true cross-track error after the transient is
    # about the estimate's error, no more than a few sigma, while exact navigation holds the line.
    noisy = max(a.summary["mission"]["max_cross_track_after_transient"].values())
    clean = max(exact.summary["mission"]["max_cross_track_after_transient"].values())
    assert clean < 0.05 and 0.3 * sigma < noisy < 4 * sigma
    r, e = a.results(), exact.results()
    ct = r["auv1.cross_track"][r["time"] >= 200.0]
    assert 0.2 * sigma < np.sqrt(np.mean(ct ** 2)) < sigma   # the per-axis noise, filtered by the closed loop
    assert np.allclose(r["auv1.x_nav"], r["auv1.x"], atol=5 * sigma) and not np.allclose(r["auv1.x_nav"], r["auv1.x"])
    assert np.array_equal(e["auv1.x_nav"], e["auv1.x"])


def test_a_third_party_vehicle_flies_the_survey_like_ours(cpf, tmp_path):
    # 2 legs of 60 m and a turn: ~200 m at 0.3 m/s
    run = cpf("run", "scenarios/survey-c-vehicle.toml", "--set", "fleet.leg_length=60.0", "--set", "fleet.n_legs=2",
              "--set", "run.stop_time=700.0", "--no-plots", out=tmp_path / "c")
    assert run.returncode == 0, run.stderr
    m, r = run.summary["mission"], run.results()
    ours, theirs = m["max_cross_track_after_transient"]["auv2"], m["max_cross_track_after_transient"]["auv3"]
    assert theirs < 0.5 and ours < 0.5
    assert set(np.unique(r["auv3.path_leg"])) >= {0.0, 1.0}   # round the turn, on its offset path
    assert run.summary["max_final_coordination_error"] < 1e-2


def test_a_split_cpf_vehicle_records_the_current_it_flies_in(cpf, tmp_path):
    # helices-current with auv3 as our split pair (CpfPathFollower + CpfVehicle) in a Gauss-Markov
    # current: the dynamics FMU's current is recorded, and it is the composite AUVs' one field.
    text = (Path(__file__).resolve().parents[1] / "scenarios" / "helices-current.toml").read_text()
    text = text.replace("direction = 0.0      # rad: flowing north",
                        "direction = 0.5\nspeed_sigma = 0.02\ndirection_sigma = 0.1\ntau = 20.0\nseed = 3")
    text = text.replace("[vehicles.auv3]\n", '[vehicles.auv3]\nvehicle = "CpfVehicle"\n')
    scenario = tmp_path / "split-current.toml"
    scenario.write_text(text)
    run = cpf("run", str(scenario), "--set", "run.stop_time=5.0", "--set", "run.step=0.005", "--no-plots",
              out=tmp_path / "out")
    assert run.returncode == 0, run.stderr
    res = run.results()
    assert "auv3.current_n" not in res   # the path follower does not know the current
    split_n, split_e = res["auv3_vehicle.current_n"], res["auv3_vehicle.current_e"]
    assert np.array_equal(split_n, res["auv1.current_n"]) and np.array_equal(split_e, res["auv1.current_e"])
    assert np.ptp(split_n) > 0 and np.ptp(split_e) > 0   # it varies (Gauss-Markov), so equality says something
    speed = np.hypot(split_n, split_e)
    assert abs(float(np.mean(speed)) - 0.1) < 0.05
