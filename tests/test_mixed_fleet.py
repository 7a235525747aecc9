"""A mixed fleet: two of our AUVs and a third-party C vehicle FMU (its own names, ENU/FLU
frames, degrees) driven by our path-following controller FMU through the mapping."""
from __future__ import annotations

import numpy as np
import pytest

from network.schedule import PeriodicOutage
from tests.conftest import ROOT

K, STEP = 0.1, 0.02


@pytest.fixture(scope="module")
def mixed_run(cpf, tmp_path_factory):
    out = tmp_path_factory.mktemp("mixed")
    run = cpf("run", "scenarios/mixed-fleet.toml", "--set", "run.stop_time=240", out=out)
    assert run.returncode == 0, run.stderr
    return run


def test_the_mixed_fleet_coordinates_as_the_theory_says(mixed_run):
    """Type II: gamma_dot = v_r whatever the vehicle, so gamma_13 obeys the exact law even
    though auv3 is another vehicle model in another FMU."""
    r = mixed_run.results()
    g13 = r["auv1.gamma"] - r["auv3.gamma"]
    outage = PeriodicOutage(period_steps=500, down_steps=375, phase_steps=0)
    up = np.array([outage.is_up(k) for k in range(len(g13))])
    n_on = np.concatenate([[0], np.cumsum(up[:-1])])
    assert np.allclose(g13, g13[0] * (1 - K * STEP) ** n_on, rtol=1e-7, atol=1e-10)
    assert abs(g13[-1]) < 0.05 * abs(g13[0])


def test_the_external_vehicle_follows_its_path(mixed_run):
    r = mixed_run.results()
    late = r["time"] >= 150.0
    e3 = r["auv3.e_norm"]
    assert e3[0] > 1.0 and e3[late].max() < 0.5
    assert e3[late].max() - e3[late].min() < 0.05            # settled in its ball
    # The contract values the controller saw are the C model's ENU/degree outputs, converted:
    assert r["auv3.z"][0] == pytest.approx(5.0) and r["auv3.x"][0] == pytest.approx(5.0)
    assert r["auv3.yaw"][0] == pytest.approx(0.0, abs=1e-12)  # psi0 = 90 deg ENU = north
    assert abs(r["auv3.force_x"][late]).max() < 20.0         # a sane thrust on the helix


def test_bad_mappings_are_rejected_before_the_run(cpf, tmp_path):
    text = ((ROOT / "scenarios" / "mixed-fleet.toml").read_text()
            .replace('x = "pos_n"', 'x = "pos_nn"'))
    bad = tmp_path / "bad.toml"
    bad.write_text(text)
    run = cpf("run", str(bad), out=tmp_path / "o")
    assert run.returncode == 2
    assert "vehicles.auv3.mapping.x" in run.stderr and "'pos_nn' is not a variable" in run.stderr
    assert "nearest: pos_n" in run.stderr
    bad.write_text((ROOT / "scenarios" / "mixed-fleet.toml").read_text().replace('force_x = "thrust"', 'force_x = "vel_x"'))
    run = cpf("run", str(bad), out=tmp_path / "o")
    assert run.returncode == 2 and "'vel_x' is an output" in run.stderr and "needs an input" in run.stderr


def test_model_exchange_and_co_simulation_versions_agree(cpf, tmp_path):
    """The same C model as a model-exchange FMU (the master integrates it with RK4) and as a
    co-simulation FMU (its own RK4): both take 0.01 s RK4 sub-steps, so they agree to rounding."""
    runs = {}
    for kind in ("CS", "ME"):
        run = cpf("run", "scenarios/mixed-fleet.toml", "--no-plots", "--set", "run.stop_time=60",
                  "--set", f'vehicles.auv3.vehicle="example:CVehicle{kind}"', out=tmp_path / kind)
        assert run.returncode == 0, run.stderr
        runs[kind] = run.results()
    for column in ("auv3.x", "auv3.y", "auv3.z", "auv3.yaw", "auv3.e_norm", "auv3.force_x", "auv3.gamma"):
        assert np.allclose(runs["CS"][column], runs["ME"][column], rtol=1e-9, atol=1e-9), column
    assert not np.array_equal(runs["CS"]["auv3.x"], runs["CS"]["auv1.x"])  # a real, different vehicle


def test_adaptive_dopri5_for_model_exchange(cpf, tmp_path):
    """The master's adaptive Dormand-Prince 5(4) on the ME build agrees with the CS build's
    RK4 to the tolerance asked; a wrong setting is rejected before the run."""
    runs = {}
    for kind, extra in (("CS", ()), ("ME", ("--set", 'vehicles.auv3.vehicle_parameters.solver="dopri5"',
                                            "--set", "vehicles.auv3.vehicle_parameters.rtol=1e-9",
                                            "--set", "vehicles.auv3.vehicle_parameters.atol=1e-11"))):
        run = cpf("run", "scenarios/mixed-fleet.toml", "--no-plots", "--set", "run.stop_time=30",
                  "--set", f'vehicles.auv3.vehicle="example:CVehicle{kind}"', *extra, out=tmp_path / kind)
        assert run.returncode == 0, run.stderr
        runs[kind] = run.results()
    for column in ("auv3.x", "auv3.y", "auv3.z", "auv3.e_norm"):
        assert np.allclose(runs["CS"][column], runs["ME"][column], rtol=0, atol=1e-6), column
    assert not np.array_equal(runs["CS"]["auv3.x"], runs["ME"]["auv3.x"])  # really another integrator
    bad = cpf("run", "scenarios/mixed-fleet.toml", "--set", 'vehicles.auv3.vehicle_parameters.solver="dopri5"',
              out=tmp_path / "bad")
    assert bad.returncode == 2 and "integrator settings apply to model-exchange FMUs" in bad.stderr


@pytest.mark.parametrize("kind", ["CS", "ME"])
def test_a_failing_external_fmu_stops_the_run_with_its_message(cpf, tmp_path, kind):
    """Zero surge mass (m = -ma_x) makes the C model's state non-finite at the first step: the
    run stops there, names the instance, the time and the FMU's own message, keeps the rows."""
    run = cpf("run", "scenarios/mixed-fleet.toml", "--no-plots", "--set", f'vehicles.auv3.vehicle="example:CVehicle{kind}"',
              "--set", "vehicles.auv3.vehicle_parameters.m=-0.81", out=tmp_path)
    assert run.returncode == 1
    assert "FMU instance 'auv3_vehicle'" in run.stderr and "at t = 0 s" in run.stderr
    assert "not finite" in run.stderr or "non-finite" in run.stderr
    assert run.summary["status"] == "failed" and run.summary["steps"] == 0
    assert (tmp_path / "results.csv").read_text().count("\n") == 2  # header + the row at t = 0
