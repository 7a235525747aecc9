"""Bad values never pass silently: a co-simulation vehicle FMU whose outputs turn NaN at t = 5 s
(its doStep still returns OK, and it accepts NaN inputs, as most FMUs do) stops the run at the
step the NaN is read, naming the instance, the FMU's variable and its contract name, the time
and the rows kept; summary.json says `failed`, the exit status is 1.

The fixture is the C vehicle of fmus/external built with nan_after = 5 (-DCV_NAN_AFTER=5.0).
"""
from __future__ import annotations

import math
import re

import numpy as np
import pytest

from fmus.external.build_c import build_c_vehicle
from tests.conftest import ROOT

STEP, NAN_AFTER = 0.02, 5.0   # the mixed fleet's step; the fixture's NaN time, s


@pytest.fixture(scope="module")
def nan_vehicle(tmp_path_factory):
    return build_c_vehicle(tmp_path_factory.mktemp("nanvehicle"), "cs", nan_after=NAN_AFTER)


def test_the_fixture_emits_nan_from_5_s_accepts_nan_inputs_and_says_ok(nan_vehicle, tmp_path):
    """What makes the fixture a fair test: on its own it never reports a problem."""
    from cosim.fmi import instantiate, load_model
    inst = instantiate(load_model(nan_vehicle, tmp_path), "faulty")
    try:
        inst.initialize(0.0, 10.0)
        read, set_thrust = inst.real_getter(["pos_n", "vel_x"]), inst.real_setter(["thrust"])
        seen = []
        for k in range(300):
            seen.append(list(read()))
            set_thrust([math.nan if k >= 260 else 10.0])
            inst.do_step(k * STEP, STEP)      # never raises, NaN input or not
        seen = np.array(seen)
        first_nan = int(np.argmax(np.isnan(seen[:, 0])))
        assert first_nan == round(NAN_AFTER / STEP) and np.isfinite(seen[:first_nan]).all()
        assert np.isnan(seen[first_nan:]).all()
    finally:
        inst.close()


def test_a_nan_output_stops_the_mixed_fleet_at_5_s_naming_the_vehicle_output(cpf, nan_vehicle, tmp_path):
    text = (ROOT / "scenarios" / "mixed-fleet.toml").read_text()
    assert 'vehicle = "example:CVehicleCS"' in text
    scenario = tmp_path / "mixed-nan.toml"
    scenario.write_text(text.replace('vehicle = "example:CVehicleCS"', f'vehicle = "{nan_vehicle}"'))
    out = tmp_path / "out"
    run = cpf("run", str(scenario), "--set", "run.stop_time=20", out=out)
    assert run.returncode == 1, run.stderr
    s = run.summary
    assert s["status"] == "failed"
    # the vehicle's first output read (its contract x), at t = 5 s, with the rows kept
    expected = ("FMU instance 'auv3_vehicle' at t = 5 s: output 'pos_n' (contract x) is nan after a doStep "
                "that returned OK; the run stops here, the 250 rows of t < 5 s are kept")
    assert s["error"].startswith(expected), s["error"]
    assert expected in run.stderr
    # results.csv keeps the rows of t = 0 .. 4.98 s, all finite; the row of t = 5 s is not written
    r = run.results()
    assert len(r["time"]) == 250 and r["time"][-1] == pytest.approx(NAN_AFTER - STEP)
    assert all(np.isfinite(v).all() for v in r.values())
    assert s["steps"] == 250


def test_a_nan_output_on_a_node_names_the_contract_too(cpf, nan_vehicle, tmp_path):
    """Distributed: the vehicle FMU on a node of its own; the node's error names the FMU's output
    and its contract name (the aliases travel with the System) and the run keeps its rows."""
    text = (ROOT / "scenarios" / "mixed-fleet.toml").read_text()
    scenario = tmp_path / "mixed-nan.toml"
    scenario.write_text(text.replace('vehicle = "example:CVehicleCS"', f'vehicle = "{nan_vehicle}"'))
    deployment = tmp_path / "deployment.toml"
    deployment.write_text('[nodes]\nnode1 = ["auv1", "auv2", "auv3"]\nnode2 = ["auv3_vehicle"]\n')
    out = tmp_path / "out"
    run = cpf("run", str(scenario), "--set", "run.stop_time=20", "--distributed", "--spawn-local",
              "--deployment", str(deployment), out=out)
    assert run.returncode == 1, run.stderr
    s = run.summary
    assert s["status"] == "failed"
    # The node reads the outputs that cross to the path follower (in its own order).
    assert re.search(r"node 'node2' failed at t = 5 s: FMU instance 'auv3_vehicle' at t = 5 s: output "
                     r"'\w+' \(contract (x|y|z|roll|pitch|yaw|u|v|w|p|q|r)\) is nan", s["error"]), s["error"]
    assert len(run.results()["time"]) == 250


def _mixed_fleet_with(tmp_path, fmu, extra_vehicle_parameters: str = ""):
    text = (ROOT / "scenarios" / "mixed-fleet.toml").read_text()
    text = text.replace('vehicle = "example:CVehicleCS"', f'vehicle = "{fmu}"')
    text = text.replace("[vehicles.auv3.vehicle_parameters]", "[vehicles.auv3.vehicle_parameters]\n" + extra_vehicle_parameters)
    scenario = tmp_path / "mixed.toml"
    scenario.write_text(text)
    return scenario


def test_an_fmu_error_quotes_its_warnings_and_errors_only_the_whole_log_is_in_fmu_log(cpf, tmp_path):
    """A chatty vehicle FMU (every call logged) with a zero surge mass: it warns at
    initialisation and fails at its first doStep; the error carries those two lines, not the
    calls, and names fmu.log, which holds every message of the run."""
    fmu = build_c_vehicle(tmp_path / "fmu", "cs", log_calls=True)
    out = tmp_path / "out"
    run = cpf("run", str(_mixed_fleet_with(tmp_path, fmu, "m = -0.81\n")), "--set", "run.stop_time=20", out=out)
    assert run.returncode == 1, run.stderr
    error = run.summary["error"]
    assert error == run.stderr.split("cpf run: failed: ", 1)[1].rstrip("\n")
    lines = error.splitlines()
    assert lines[0] == "FMU instance 'auv3_vehicle' at t = 0 s: doStep from t = 0 s returned ERROR"
    assert lines[1] == "  FMU warnings and errors:"
    assert lines[2].startswith("    [WARNING] fmi2ExitInitializationMode: suspicious parameters")
    assert lines[3].startswith("    [ERROR] fmi2DoStep: non-finite state at t = 0.01 s") and "m + ma_x = 0" in lines[3]
    assert lines[4] == f"  whole FMU log: {out / 'fmu.log'}" and len(lines) == 5
    log = (out / "fmu.log").read_text().splitlines()
    assert log[0] == "auv3_vehicle [OK] fmi2Instantiate: auv3_vehicle (CVehicleCS) ready"
    assert "auv3_vehicle [OK] fmi2DoStep: t = 0 s, h = 0.02 s" in log
    assert [line for line in log if "[OK]" not in line] == [line.replace("    [", "auv3_vehicle [", 1) for line in lines[2:4]]


def test_a_long_chatty_log_stays_in_fmu_log_the_error_stays_short(cpf, tmp_path):
    fmu = build_c_vehicle(tmp_path / "fmu", "cs", nan_after=NAN_AFTER, log_calls=True)
    out = tmp_path / "out"
    run = cpf("run", str(_mixed_fleet_with(tmp_path, fmu)), "--set", "run.stop_time=20", out=out)
    assert run.returncode == 1, run.stderr
    error = run.summary["error"]
    assert error.splitlines() == [
        "FMU instance 'auv3_vehicle' at t = 5 s: output 'pos_n' (contract x) is nan after a doStep that returned "
        "OK; the run stops here, the 250 rows of t < 5 s are kept", f"  whole FMU log: {out / 'fmu.log'}"]
    log = (out / "fmu.log").read_text().splitlines()
    do_steps = [line for line in log if line.startswith("auv3_vehicle [OK] fmi2DoStep: ")]
    assert len(do_steps) == 250 and do_steps[-1] == "auv3_vehicle [OK] fmi2DoStep: t = 4.98 s, h = 0.02 s"
    assert len(log) > 3 * 250
