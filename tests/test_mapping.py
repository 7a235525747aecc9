"""The ENU-FLU frame preset against rotation matrices: NED state -> ENU/FLU -> back."""
from __future__ import annotations

import math

import numpy as np
import pytest

from cosim.mapping import MappingError, parse_mapping

NED_TO_ENU = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
FLU_TO_FRD = np.diag([1.0, -1.0, -1.0])


def rot_zyx(roll, pitch, yaw):
    cr, sr, cp, sp, cy, sy = math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch), math.cos(yaw), math.sin(yaw)
    return np.array([[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                     [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                     [-sp, cp * sr, cp * cr]])


def euler_zyx(R):
    return math.atan2(R[2, 1], R[2, 2]), -math.asin(R[2, 0]), math.atan2(R[1, 0], R[0, 0])


@pytest.mark.parametrize("seed", range(20))
def test_enu_flu_preset_recovers_the_ned_state(seed):
    rng = np.random.default_rng(seed)
    roll, pitch, yaw = rng.uniform(-1, 1), rng.uniform(-1.2, 1.2), rng.uniform(-3, 3)
    pos, nu, om, force, torque = (rng.normal(size=3) for _ in range(5))
    R_ned = rot_zyx(roll, pitch, yaw)                       # body FRD -> NED
    R_enu = NED_TO_ENU @ R_ned @ FLU_TO_FRD                 # body FLU -> ENU
    phi, theta, psi = euler_zyx(R_enu)
    pos_enu, nu_flu, om_flu = NED_TO_ENU @ pos, FLU_TO_FRD @ nu, FLU_TO_FRD @ om
    fmu = {"pos_e": pos_enu[0], "pos_n": pos_enu[1], "pos_u": pos_enu[2],
           "phi_deg": math.degrees(phi), "theta_deg": math.degrees(theta), "psi_deg": math.degrees(psi),
           "vel_x": nu_flu[0], "vel_y": nu_flu[1], "vel_z": nu_flu[2],
           "rate_x": om_flu[0], "rate_y": om_flu[1], "rate_z": om_flu[2]}
    m = parse_mapping({"frame": "ENU-FLU", "x": "pos_n", "y": "pos_e", "z": "pos_u",
                       "roll": {"var": "phi_deg", "unit": "deg"}, "pitch": {"var": "theta_deg", "unit": "deg"},
                       "yaw": {"var": "psi_deg", "unit": "deg"}, "u": "vel_x", "v": "vel_y", "w": "vel_z",
                       "p": "rate_x", "q": "rate_y", "r": "rate_z", "force_x": "thrust",
                       "torque_x": "tau_roll", "torque_y": "tau_pitch", "torque_z": "tau_yaw"}, "mapping")
    got = {c: m[c].scale * fmu[m[c].variable] + m[c].offset for c in ("x", "y", "z", "roll", "pitch", "u", "v",
                                                                     "w", "p", "q", "r")}
    assert np.allclose([got["x"], got["y"], got["z"]], pos)
    assert np.allclose([got["u"], got["v"], got["w"]], nu) and np.allclose([got["p"], got["q"], got["r"]], om)
    assert got["roll"] == pytest.approx(roll) and got["pitch"] == pytest.approx(pitch)
    yaw_got = m["yaw"].scale * fmu["psi_deg"] + m["yaw"].offset
    assert math.remainder(yaw_got - yaw, 2 * math.pi) == pytest.approx(0.0, abs=1e-9)
    # Forces go the other way: the FMU receives the FLU components of the FRD torque.
    flu_torque = FLU_TO_FRD @ torque
    for axis, name in enumerate(("torque_x", "torque_y", "torque_z")):
        a, b = m[name].inverse()
        assert a * torque[axis] + b == pytest.approx(flu_torque[axis])
    assert m["force_x"].inverse() == (1.0, 0.0)


@pytest.mark.parametrize("table, words", [
    ({"frame": "ECEF"}, "mapping.frame: expected one of"),
    ({"yaww": "psi"}, "did you mean yaw"),
    ({"yaw": {"var": "psi", "unit": "grad"}}, "mapping.yaw.unit"),
    ({"yaw": {"var": "psi", "scale": 0}}, "must not be zero"),
    ({"yaw": {"name": "psi"}}, "expected a variable name"),
])
def test_bad_mappings_name_the_key(table, words):
    with pytest.raises(MappingError, match=words.replace("(", r"\(")):
        parse_mapping(table, "mapping")
