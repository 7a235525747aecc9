"""A vehicle made of several FMUs in an SSP system: the example LaggedVehicle.ssp (our CpfVehicle
behind a CpfThrustLag on its surge force) flies the paper fleet as auv3, flattened into the
master's graph, and coordinates; the lag is in the loop; a bad system or mapping is exit 2."""
from __future__ import annotations

import zipfile
from pathlib import Path

import numpy as np
import pytest

from tests.conftest import ROOT

pytestmark = pytest.mark.slow
SCENARIO = ROOT / "scenarios" / "lagged-vehicle-ssp.toml"


def test_the_system_is_flattened_into_the_masters_graph(build_dir) -> None:
    from cosim.run import load_run
    from cosim.scenario import instances_of_vehicles
    _, _, scn, system = load_run(SCENARIO, build_dir)
    names = {s.name for s in system.instances}
    assert {"auv3", "auv3_coord", "auv3_vehicle_hull", "auv3_vehicle_thrust"} <= names
    links = {(c.src, c.src_var, c.dst, c.dst_var) for c in system.connections}
    assert ("auv3", "force_x", "auv3_vehicle_thrust", "force_x_cmd") in links        # contract in -> the lag
    assert ("auv3_vehicle_thrust", "force_x", "auv3_vehicle_hull", "force_x") in links  # inside the system
    assert ("auv3", "torque_z", "auv3_vehicle_hull", "torque_z") in links
    assert ("auv3_vehicle_hull", "yaw", "auv3", "yaw") in links                       # contract out
    assert instances_of_vehicles(scn)["auv3"][2:] == ["auv3_vehicle_hull", "auv3_vehicle_thrust"]
    thrust = next(s for s in system.instances if s.name == "auv3_vehicle_thrust")
    assert thrust.start["tau"] == 0.5 and not thrust.feedthrough    # a state: read at the step's start


def test_the_lagged_vehicle_flies_the_paper_fleet_to_coordination(cpf, tmp_path) -> None:
    run = cpf("run", str(SCENARIO), "--no-plots", out=tmp_path / "out")
    assert run.returncode == 0, run.stderr
    s = run.summary
    assert s["status"] == "completed"
    assert s["max_final_coordination_error"] < 0.2          # measured 0.047 at 600 s
    r = run.results()
    assert r["auv3.gamma_dot"][-1] == pytest.approx(s["v_L_star"], abs=2e-3)
    assert np.max(r["auv3.e_norm"][r["time"] >= 300.0]) < 1.0   # on its path after the transient


def test_the_lag_is_in_the_loop(cpf, tmp_path) -> None:
    """A thrust that takes 10^6 s to build up leaves auv3 where it started; 0.5 s does not."""
    moved = {}
    for tau in (0.5, 1e6):
        scenario = tmp_path / f"tau{tau:g}.toml"
        scenario.write_text(SCENARIO.read_text().replace('"thrust.tau" = 0.5', f'"thrust.tau" = {tau!r}'))
        run = cpf("run", str(scenario), "--set", "run.stop_time=60.0", "--no-plots", out=tmp_path / f"t{tau:g}")
        assert run.returncode == 0, run.stderr
        r = run.results()
        moved[tau] = float(np.sum(np.hypot(np.diff(r["auv3.x"]), np.diff(r["auv3.y"]))))   # distance sailed
    assert moved[0.5] > 5.0 and moved[1e6] < 0.05 * moved[0.5], moved   # measured 7.7 m and 0.075 m


@pytest.mark.parametrize("edit, key, words", [
    (lambda s: s.replace('"thrust.tau" = 0.5', '"thrustt.tau" = 0.5'), "vehicles.auv3.vehicle_parameters.thrustt.tau",
     "a vehicle made of an SSP system takes '<component>.<variable>'"),
    (lambda s: s.replace('"thrust.tau" = 0.5', '"thrust.tau" = true'), "vehicles.auv3.vehicle_parameters.thrust.tau",
     "expected Real"),
    (lambda s: s.replace('z0 = 0.0\n\n[vehicles.auv3.vehicle_parameters]',
                         'z0 = 0.0\nmapping = { yaw = "heading" }\n\n[vehicles.auv3.vehicle_parameters]'),
     "vehicles.auv3.mapping.yaw", "'heading' is not a connector of LaggedVehicle"),
    (lambda s: s.replace('"example:LaggedVehicle"', '"missing.ssp"'), "vehicles.auv3.vehicle", "missing.ssp"),
])
def test_a_bad_vehicle_system_is_exit_2_naming_the_key(edit, key, words, cpf, tmp_path) -> None:
    scenario = tmp_path / "bad.toml"
    scenario.write_text(edit(SCENARIO.read_text()))
    run = cpf("run", str(scenario), out=tmp_path / "out")
    assert run.returncode == 2, run.stdout + run.stderr
    assert key in run.stderr and words in run.stderr, run.stderr
    assert not (tmp_path / "out" / "results.csv").exists()


def test_a_system_with_a_dangling_connector_is_refused(cpf, build_dir, tmp_path) -> None:
    from cosim.vehicle_system import lagged_vehicle
    good = lagged_vehicle(tmp_path / "ex", build_dir / "CpfVehicle.fmu", build_dir / "CpfThrustLag.fmu")
    bad = tmp_path / "dangling.ssp"
    with zipfile.ZipFile(good) as src, zipfile.ZipFile(bad, "w") as dst:
        for name in src.namelist():
            data = src.read(name)
            if name == "SystemStructure.ssd":
                data = data.replace(b'<ssd:Connection startConnector="torque_z" endConnector="torque_z" endElement="hull" />', b"")
            dst.writestr(name, data)
    assert zipfile.ZipFile(bad).read("SystemStructure.ssd") != zipfile.ZipFile(good).read("SystemStructure.ssd")
    scenario = tmp_path / "s.toml"
    scenario.write_text(SCENARIO.read_text().replace('"example:LaggedVehicle"', f'"{bad}"'))
    run = cpf("run", str(scenario), out=tmp_path / "out")
    assert run.returncode == 2 and f"{bad}: ssd:Connector 'torque_z': a system input connected to nothing" in run.stderr


def test_distributed_the_systems_fmus_stay_together_and_the_numbers_are_the_same(cpf, tmp_path) -> None:
    runs = {}
    for label, extra in (("here", ()), ("nodes", ("--distributed", "--spawn-local", "2"))):
        run = cpf("run", str(SCENARIO), "--set", "run.stop_time=20.0", "--no-plots", *extra, out=tmp_path / label)
        assert run.returncode == 0, run.stderr
        runs[label] = (tmp_path / label / "results.csv").read_bytes()
    assert runs["here"] == runs["nodes"]
    import json
    instances = json.loads((tmp_path / "nodes" / "run.json").read_text())["instances"]   # node -> its FMUs
    [node] = [n for n, names in instances.items() if "auv3" in names]
    assert {"auv3_coord", "auv3_vehicle_hull", "auv3_vehicle_thrust"} <= set(instances[node])


def test_check_fmu_takes_a_vehicle_system(cpf, build_dir, tmp_path) -> None:
    from cosim.vehicle_system import lagged_vehicle
    ssp = lagged_vehicle(tmp_path / "ex", build_dir / "CpfVehicle.fmu", build_dir / "CpfThrustLag.fmu")
    run = cpf("check-fmu", str(ssp))
    assert run.returncode == 0, run.stdout + run.stderr
    assert "an SSP vehicle system of 2 FMUs (hull, thrust)" in run.stdout and "part thrust:" in run.stdout
    assert run.stdout.count("PASS") == 2
    bad_map = tmp_path / "map.toml"
    bad_map.write_text('[mapping]\nyaw = "heading"\n')
    run = cpf("check-fmu", str(ssp), "--map", str(bad_map))
    assert run.returncode == 1 and "yaw       -> connector 'heading': not a connector" in run.stdout
    broken = tmp_path / "broken.ssp"
    broken.write_bytes(b"not a zip")
    run = cpf("check-fmu", str(broken))
    assert run.returncode == 2 and f"{broken}: package: not a readable SSP package" in run.stderr
