"""The real FMUs (fmpy) on the new paths: CpfAuv on a lawnmower in a current with noisy fixes
gives the in-process closed loop's numbers; CpfPathFollower + CpfVehicle fly a line in a
current (String, Integer and Real parameters of the new families set through FMI)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from fmus.physics import closed_loop as cl
from tests.test_paths import FAMILIES, GAINS, start_on

H = 0.1
H_SPLIT = 0.005  # the sampled controller on these gains (docs/paths.md)


def instantiate(path, name):
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave
    md = read_model_description(str(path))
    unzip = extract(str(path))
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=unzip, modelIdentifier=md.coSimulation.modelIdentifier,
                    instanceName=name)
    fmu.instantiate()
    fmu.setupExperiment(startTime=0.0)
    return fmu, {v.name: v for v in md.modelVariables}


def set_values(fmu, variables, values: dict) -> None:
    for name, value in values.items():
        var = variables[name]
        setter = {"Real": fmu.setReal, "Integer": fmu.setInteger, "Boolean": fmu.setBoolean,
                  "String": fmu.setString}[var.type]
        setter([var.valueReference], [value])


def reals(fmu, variables, names) -> list[float]:
    return fmu.getReal([variables[n].valueReference for n in names])


LAWN_RUN = {**start_on({**FAMILIES["lawnmower-offset"], **GAINS}), "current_speed": 0.2, "current_direction": 1.2,
            "current_speed_sigma": 0.03, "current_tau": 120.0, "current_seed": 5, "nav_fix_period": 1.0,
            "nav_fix_sigma": 0.3, "nav_seed": 9, "internal_step": 0.02}


def test_cpf_auv_flies_a_lawnmower_as_the_closed_loop(fmu_paths) -> None:
    names = list(cl.OUTPUT_NAMES)
    fmu, variables = instantiate(fmu_paths["CpfAuv"], "auv")
    try:
        set_values(fmu, variables, {k: (int(v) if variables[k].type == "Integer" else v) for k, v in LAWN_RUN.items()})
        fmu.enterInitializationMode()
        fmu.exitInitializationMode()
        set_values(fmu, variables, {"v_r": 0.8})
        rows = [reals(fmu, variables, names)]
        for k in range(1500):  # 150 s: the first leg and into the first turn
            fmu.doStep(currentCommunicationPoint=k * H, communicationStepSize=H)
            rows.append(reals(fmu, variables, names))
    finally:
        fmu.terminate()
        fmu.freeInstance()
    setup = cl.auv_setup(LAWN_RUN)
    y, ref = setup.y0, [cl.outputs(setup.y0, 0.8, setup)]
    for _ in range(1500):
        y, out = cl.advance(y, 0.8, H, setup)
        ref.append(out)
    rows, ref = np.array(rows), np.array(ref)
    assert np.array_equal(rows[1:], ref[1:])  # the same kernels, the same numbers (row 0: v_r set after init)
    col = {n: rows[:, i] for i, n in enumerate(names)}
    assert np.max(np.abs(col["cross_track"][600:])) < 1.5 and np.max(col["path_leg"]) == 0.0
    assert np.std(col["x_nav"] - col["x"]) > 0.05 and np.all(np.abs(col["current_n"]) > 0.0)


def composite_cross_track(params: dict, seconds: float) -> float:
    setup = cl.auv_setup(params)
    y = setup.y0
    for _ in range(int(round(seconds / H))):
        y, out = cl.advance(y, 0.8, H, setup)
    return out[cl.OUTPUT_NAMES.index("cross_track")]


@pytest.mark.parametrize("nav", [{}, {"nav_fix_period": 2.0, "nav_fix_sigma": 0.2, "nav_seed": 1}])
def test_path_follower_and_vehicle_fly_a_line_in_a_current(fmu_paths, nav) -> None:
    """The split pair settles where the composite does (h = 0.005 s: at 0.01 s the sampled
    controller settles 2.6 m off the line in this 0.15 m/s current, docs/paths.md)."""
    from fmus.contract import CONTRACT_INPUT_NAMES, CONTRACT_OUTPUT_NAMES
    line = start_on({**FAMILIES["line"], **GAINS, "path_heading": 0.5})
    init = {k: v for k, v in line.items() if k.startswith("init_")}
    flow = {"current_speed": 0.15, "current_direction": -1.0}
    veh, vv = instantiate(fmu_paths["CpfVehicle"], "vehicle")
    pf, pv = instantiate(fmu_paths["CpfPathFollower"], "pf")
    try:
        set_values(veh, vv, {**init, **flow, "internal_step": 0.02})
        pf_params = {k: v for k, v in line.items() if k in pv and k not in ("init_yaw", "init_u")}
        set_values(pf, pv, {**pf_params, **nav, "internal_step": 0.02})
        for f in (veh, pf):
            f.enterInitializationMode()
            f.exitInitializationMode()
        set_values(pf, pv, {"v_r": 0.8})
        log = []
        for k in range(int(round(100.0 / H_SPLIT))):
            state = reals(veh, vv, CONTRACT_OUTPUT_NAMES)
            pf.setReal([pv[n].valueReference for n in CONTRACT_OUTPUT_NAMES], state)
            forces = reals(pf, pv, CONTRACT_INPUT_NAMES)
            veh.setReal([vv[n].valueReference for n in CONTRACT_INPUT_NAMES], forces)
            log.append(reals(pf, pv, ["cross_track", "e_norm", "x_nav", "path_leg"]) + state[0:2]
                       + reals(veh, vv, ["current_n", "current_e"]))
            veh.doStep(currentCommunicationPoint=k * H_SPLIT, communicationStepSize=H_SPLIT)
            pf.doStep(currentCommunicationPoint=k * H_SPLIT, communicationStepSize=H_SPLIT)
    finally:
        for f in (veh, pf):
            f.terminate()
            f.freeInstance()
    log = np.array(log)
    assert np.all(np.isfinite(log)) and np.all(log[:, 3] == 0.0)
    assert log[-1, 6] == pytest.approx(0.15 * math.cos(-1.0)) and log[-1, 7] == pytest.approx(0.15 * math.sin(-1.0))
    steady = composite_cross_track({**line, **flow}, 100.0)  # about -0.40 m
    late = log[len(log) // 2:]
    if nav:  # the controller puts the ESTIMATE where the composite puts the vehicle; dead reckoning
        # lags the truth by v_c x (time since the fix), 1 s on average: the vehicle sits that far across
        n = np.array([-math.sin(0.5), math.cos(0.5)])  # the line's starboard normal
        lag = 1.0 * 0.15 * np.array([math.cos(-1.0), math.sin(-1.0)]) @ n
        assert abs(np.mean(late[:, 0]) - (steady + lag)) < 0.1 and np.std(late[:, 2] - late[:, 4]) > 0.01
    else:
        assert abs(log[-1, 0] - steady) < 0.02 and np.all(late[:, 2] == late[:, 4])
