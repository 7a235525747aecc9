"""The AUV split in two along the vehicle interface contract (docs/vehicle-contract.md).

Pure helpers for the dynamics-only vehicle FMU (CpfVehicle) and the path-following
controller FMU (CpfPathFollower).  They reuse the composite AUV's functions unchanged
(vehicle_rhs, pf_control, euler_to_quat, ...); the only new physics is how the two halves
meet at the communication points:

- the vehicle integrates (7.1)-(7.2) with its forces held over [t_k, t_k + h]
  (zero-order hold), RK4 sub-steps and the quaternion renormalised as in closed_loop_step;
- the controller evaluates pf_control once per communication step, on the vehicle state
  at t_k, and integrates only the virtual target (gamma, and eta for Type I) over the step,
  with that vehicle state held.

vehicle_step_py / controller_forces_py / target_advance_py state the physics (readable);
the names without _py run the compiled kernels (C or numba, _jit.compiled_kernels) when on.

The composite CpfAuv instead evaluates the controller inside every RK4 stage.  Sampling the
controller is what separates the two: O(h) in the trajectories, and unstable once h passes
about 2 J_xx / k_z (the roll loop, z2' ~ -(k_z / J_xx) z2 = -40 1/s z2 with the defaults).
"""
from __future__ import annotations

import math
from typing import Mapping

import numpy as np

from ._jit import JIT_ENABLED, compiled_kernels
from .closed_loop import INITIAL_PARAMS, PF_TYPE_I, PF_TYPE_II, SETUP_DEFAULTS, sub_steps
from .params import CKETA, VEHICLE_PARAMS, vehicle_array
from .path import cross_track, path_leg, path_point
from .pf_controller import pf_control
from .vehicle import N_STATE, euler_to_quat, quat_to_rot, rot_to_euler, vehicle_rhs

STILL = (0.0, 0.0, 0.0)

# The contract's variables, in order (name, doc [unit]); docs/vehicle-contract.md.
from ..contract import (CONTRACT_INPUT_NAMES, CONTRACT_INPUTS, CONTRACT_OUTPUT_NAMES,  # noqa: E402,F401
                           CONTRACT_OUTPUTS)

# Initial state of the vehicle: the composite AUV's names and defaults, less its target's.
VEHICLE_INITIAL_PARAMS = tuple(p for p in INITIAL_PARAMS if p[0] not in ("init_gamma", "init_eta"))
DEFAULT_INTERNAL_STEP = SETUP_DEFAULTS["internal_step"]  # s, as the composite AUV


def _positive_step(value: object) -> float:
    step = float(value)
    if not step > 0.0:
        raise ValueError(f"internal_step: expected a positive step in s, got {value}")
    return step


def _check_known(values: Mapping[str, object], known: set[str], what: str) -> None:
    unknown = sorted(set(values) - known)
    if unknown:
        raise KeyError(f"unknown {what} parameter(s) {unknown}")


# -- the vehicle ---------------------------------------------------------------------------

def vehicle_setup(values: Mapping[str, object]) -> tuple[np.ndarray, np.ndarray, float]:
    """(x0 (13), vehicle array, internal_step) from the vehicle FMU's named parameters."""
    known = {s.name for s in VEHICLE_PARAMS} | {n for n, _, _ in VEHICLE_INITIAL_PARAMS} | {"internal_step"}
    _check_known(values, known, "vehicle")
    v = {**{n: d for n, d, _ in VEHICLE_INITIAL_PARAMS}, "internal_step": DEFAULT_INTERNAL_STEP, **values}
    vp = vehicle_array({s.name: v[s.name] for s in VEHICLE_PARAMS if s.name in v})
    x0 = state_from_contract([float(v[n]) for n, _, _ in VEHICLE_INITIAL_PARAMS])
    return x0, vp, _positive_step(v["internal_step"])


def vehicle_step_py(x, u1, u2, dt, n_sub, vp, current=STILL):
    """n_sub RK4 sub-steps of (7.1)-(7.2) with the forces (u1, u2) and the current (NED, m/s)
    held; quaternion renormalised after each sub-step exactly as closed_loop_step does."""
    x = x.copy()
    for _ in range(n_sub):
        k1 = vehicle_rhs(x, u1, u2, vp, current)
        k2 = vehicle_rhs(x + 0.5 * dt * k1, u1, u2, vp, current)
        k3 = vehicle_rhs(x + 0.5 * dt * k2, u1, u2, vp, current)
        k4 = vehicle_rhs(x + dt * k3, u1, u2, vp, current)
        x = x + (dt / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        qn = math.sqrt(x[3] ** 2 + x[4] ** 2 + x[5] ** 2 + x[6] ** 2)
        x[3:7] = x[3:7] / qn
    return x


def vehicle_step(x, u1, u2, dt, n_sub, vp, current=STILL):
    """vehicle_step_py, compiled when the compiled kernels are on."""
    if JIT_ENABLED:
        kernel = compiled_kernels().vehicle_advance
        c = [float(v) for v in current]
        return kernel(x, float(u1), float(u2[0]), float(u2[1]), float(u2[2]), float(dt), int(n_sub), vp, *c)[0]
    return vehicle_step_py(x, u1, u2, dt, n_sub, vp, current)


def vehicle_advance(x: np.ndarray, forces, step_size: float, internal_step: float,
                    vp: np.ndarray, current=STILL) -> tuple[np.ndarray, list[float]]:
    """One communication step of the vehicle, forces = (force_x, torque_x, torque_y, torque_z),
    in the current (N, E, D, m/s) held over the step: the new state and its contract outputs."""
    n, dt = sub_steps(step_size, internal_step)
    f = [float(v) for v in forces]
    if JIT_ENABLED:
        kernel = compiled_kernels().vehicle_advance
        x, out = kernel(x, f[0], f[1], f[2], f[3], dt, n, vp, float(current[0]), float(current[1]),
                        float(current[2]))
        return x, out.tolist()
    x = vehicle_step_py(x, f[0], np.array(f[1:4]), dt, n, vp, current)
    return x, contract_outputs(x)


def contract_outputs(x: np.ndarray) -> list[float]:
    """The contract's 12 outputs (CONTRACT_OUTPUTS order) of the vehicle state x (13)."""
    roll, pitch, yaw = rot_to_euler(quat_to_rot(x[3:7]))
    return [float(x[0]), float(x[1]), float(x[2]), float(roll), float(pitch), float(yaw),
            float(x[7]), float(x[8]), float(x[9]), float(x[10]), float(x[11]), float(x[12])]


def state_from_contract(values) -> np.ndarray:
    """Vehicle state x (13, quaternion attitude) from the contract's 12 values."""
    x = np.empty(N_STATE)
    x[0:3] = (values[0], values[1], values[2])
    x[3:7] = euler_to_quat(float(values[3]), float(values[4]), float(values[5]))
    x[7:13] = (values[6], values[7], values[8], values[9], values[10], values[11])
    return x


# -- the path-following controller ---------------------------------------------------------

def controller_forces(x: np.ndarray, gamma: float, vp_model: np.ndarray, pp: np.ndarray,
                      cp: np.ndarray) -> tuple[list[float], float, list[float]]:
    """controller_forces_py, compiled when the compiled kernels are on."""
    if JIT_ENABLED:
        state_control = compiled_kernels().state_control
        v = state_control(x, float(gamma), vp_model, pp, cp).tolist()
        return v[0:4], v[4], v[5:8]
    return controller_forces_py(x, gamma, vp_model, pp, cp)


def controller_forces_py(x: np.ndarray, gamma: float, vp_model: np.ndarray, pp: np.ndarray,
                         cp: np.ndarray) -> tuple[list[float], float, list[float]]:
    """pf_control at (x, gamma): ([force_x, torque_x, torque_y, torque_z], alpha3, e (3))."""
    u1, u2, alpha3, e = pf_control(x, gamma, vp_model, pp, cp)
    return ([float(u1), float(u2[0]), float(u2[1]), float(u2[2])], float(alpha3),
            [float(e[0]), float(e[1]), float(e[2])])


def target_rhs(gamma: float, eta: float, x: np.ndarray, v_r: float, pf_type: int,
               vp_model: np.ndarray, pp: np.ndarray, cp: np.ndarray) -> tuple[float, float]:
    """(gamma', eta') of the virtual target, vehicle state x held (as in closed_loop_rhs)."""
    if pf_type == PF_TYPE_I:
        _, _, alpha3, _ = pf_control(x, gamma, vp_model, pp, cp)
        return v_r + eta, -alpha3 - cp[CKETA] * eta
    return v_r, 0.0


def target_advance(gamma: float, eta: float, x: np.ndarray, v_r: float, step_size: float,
                   internal_step: float, pf_type: int, vp_model: np.ndarray, pp: np.ndarray,
                   cp: np.ndarray) -> tuple[float, float]:
    """target_advance_py, compiled when the compiled kernels are on (Type I; Type II is one addition)."""
    if JIT_ENABLED and pf_type == PF_TYPE_I:
        kernel = compiled_kernels().target_advance
        n, dt = sub_steps(step_size, internal_step)
        return kernel(float(gamma), float(eta), x, float(v_r), dt, n, vp_model, pp, cp)
    return target_advance_py(gamma, eta, x, v_r, step_size, internal_step, pf_type, vp_model, pp, cp)


def target_advance_py(gamma: float, eta: float, x: np.ndarray, v_r: float, step_size: float,
                      internal_step: float, pf_type: int, vp_model: np.ndarray, pp: np.ndarray,
                      cp: np.ndarray) -> tuple[float, float]:
    """(gamma, eta) over one communication step with the vehicle state x held: RK4 sub-steps
    no longer than internal_step (Type II: gamma + v_r h exactly, eta stays 0)."""
    if pf_type == PF_TYPE_II:
        return gamma + v_r * step_size, 0.0
    if pf_type != PF_TYPE_I:
        raise ValueError(f"pf_type: expected 1 (Type I) or 2 (Type II), got {pf_type}")
    n, dt = sub_steps(step_size, internal_step)
    f = lambda g, e: target_rhs(g, e, x, v_r, pf_type, vp_model, pp, cp)  # noqa: E731
    for _ in range(n):
        k1 = f(gamma, eta)
        k2 = f(gamma + 0.5 * dt * k1[0], eta + 0.5 * dt * k1[1])
        k3 = f(gamma + 0.5 * dt * k2[0], eta + 0.5 * dt * k2[1])
        k4 = f(gamma + dt * k3[0], eta + dt * k3[1])
        gamma += dt / 6.0 * (k1[0] + 2.0 * k2[0] + 2.0 * k3[0] + k4[0])
        eta += dt / 6.0 * (k1[1] + 2.0 * k2[1] + 2.0 * k3[1] + k4[1])
    return gamma, eta


def true_errors_py(x: np.ndarray, gamma: float, pp: np.ndarray) -> list[float]:
    """[e_x, e_y, e_z, cross_track, path_leg] of the true vehicle state x against p_d(gamma)."""
    e = quat_to_rot(x[3:7]).T @ (x[0:3] - path_point(gamma, pp)[0])
    return [float(e[0]), float(e[1]), float(e[2]), cross_track(x[0:3], gamma, pp), path_leg(gamma, pp)]


def true_errors(x: np.ndarray, gamma: float, pp: np.ndarray) -> list[float]:
    """true_errors_py, compiled when the compiled kernels are on."""
    if JIT_ENABLED:
        kernel = compiled_kernels().true_errors
        return kernel(x, float(gamma), pp).tolist()
    return true_errors_py(x, gamma, pp)
