"""AUV + PF controller + virtual-target dynamics as one closed loop, with fixed-step RK4.

State y (15): the vehicle state (13), gamma, eta.
Type II (pf_type = 2): gamma_dot = v_r, eta = 0.
Type I  (pf_type = 1): gamma_dot = v_r + eta, eta_dot = -alpha3 - k_eta eta (appendix step 4).
v_r is held constant over a call (zero-order hold at the communication step).
"""
from __future__ import annotations

import math

import numpy as np

from ._jit import jit
from .params import CKETA
from .pf_controller import pf_control
from .vehicle import N_STATE, vehicle_rhs

N_CLOSED = N_STATE + 2
I_GAMMA = N_STATE
I_ETA = N_STATE + 1
PF_TYPE_I = 1
PF_TYPE_II = 2


@jit
def closed_loop_rhs(y, v_r, pf_type, vp_plant, vp_model, pp, cp):
    x = y[0:N_STATE]
    u1, u2, alpha3, _ = pf_control(x, y[I_GAMMA], vp_model, pp, cp)
    dy = np.empty(N_CLOSED)
    dy[0:N_STATE] = vehicle_rhs(x, u1, u2, vp_plant)
    if pf_type == PF_TYPE_I:
        dy[I_GAMMA] = v_r + y[I_ETA]
        dy[I_ETA] = -alpha3 - cp[CKETA] * y[I_ETA]
    else:
        dy[I_GAMMA] = v_r
        dy[I_ETA] = 0.0
    return dy


@jit
def closed_loop_step(y, v_r, dt, n_sub, pf_type, vp_plant, vp_model, pp, cp):
    """Advance y by n_sub RK4 sub-steps of size dt (lands exactly on t + n_sub*dt)."""
    y = y.copy()
    for _ in range(n_sub):
        k1 = closed_loop_rhs(y, v_r, pf_type, vp_plant, vp_model, pp, cp)
        k2 = closed_loop_rhs(y + 0.5 * dt * k1, v_r, pf_type, vp_plant, vp_model, pp, cp)
        k3 = closed_loop_rhs(y + 0.5 * dt * k2, v_r, pf_type, vp_plant, vp_model, pp, cp)
        k4 = closed_loop_rhs(y + dt * k3, v_r, pf_type, vp_plant, vp_model, pp, cp)
        y = y + (dt / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        # Keep the quaternion on the unit sphere (RK4 drifts off it slowly).
        qn = math.sqrt(y[3] ** 2 + y[4] ** 2 + y[5] ** 2 + y[6] ** 2)
        y[3:7] = y[3:7] / qn
    return y


def sub_steps(step_size: float, internal_step: float) -> tuple[int, float]:
    """Whole number of RK4 sub-steps no longer than internal_step that land on step_size."""
    n = max(1, int(math.ceil(step_size / internal_step - 1e-9)))
    return n, step_size / n
