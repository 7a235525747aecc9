"""The compiled kernels (fmus/physics/kernels.py) against the readable physics they restate:
the same numbers to round-off over many communication steps, for every entry point the FMUs
call.  With numba off (CPF_NO_JIT=1) both sides are Python and the test still compares
the tuple kernels with the NumPy statement of the equations."""
from __future__ import annotations

import numpy as np
import pytest

from fmus.physics import closed_loop as cl
from fmus.physics import kernels as K
from fmus.physics import split

REL = 1e-12
PAPER_AUV2 = {"z0": -5.0, "init_x": 5.0, "init_y": -15.0, "init_z": 0.0}  # scenarios/paper-fig5.toml
STARTS = [
    PAPER_AUV2,
    {**PAPER_AUV2, "pf_type": cl.PF_TYPE_I, "init_eta": 0.05, "init_u": 0.4, "init_yaw": 0.7},
    {"init_x": -14.0, "init_y": -14.0, "init_u": 0.5, "init_roll": 0.1, "init_pitch": -0.05, "init_yaw": 0.3,
     "init_r": 0.02, "mass": 35.0, "k_roll": 0.0},
]


def close(a, b) -> float:
    """Largest |a - b| relative to max(1, |b|), element-wise."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    assert np.all(np.isfinite(a)) and np.all(np.isfinite(b))
    return float(np.max(np.abs(a - b) / np.maximum(1.0, np.abs(b))))


@pytest.mark.parametrize("start", STARTS)
def test_closed_loop_kernel_follows_the_readable_closed_loop(start) -> None:
    setup = cl.auv_setup(start)
    n, dt = cl.sub_steps(0.1, setup.internal_step)
    args = (setup.pf_type, setup.vehicle, setup.vehicle, setup.path, setup.control, cl.ENV_ZERO)
    y_k, y_p, worst = setup.y0.copy(), setup.y0.copy(), 0.0
    for k in range(150):  # 15 s: the vehicle turns onto its path, the controller works hard
        v_r = 0.5 - 0.1 * np.sin(0.05 * k)
        y_k, out_k = K.closed_loop_advance(y_k, v_r, dt, n, *args)
        y_p = cl.closed_loop_step_py(y_p, v_r, dt, n, *args)
        worst = max(worst, close(y_k, y_p), close(out_k, cl.outputs_py(y_p, v_r, setup)),
                    close(K.closed_loop_outputs(y_k, v_r, setup.vehicle, setup.path, setup.control, cl.ENV_ZERO), out_k))
    assert worst < REL
    assert close(y_p, setup.y0) > 1e-3  # it moved


def test_the_fmu_entry_points_are_the_kernels() -> None:
    """advance (CpfAuv) = closed_loop_step + outputs, bit for bit, on either path."""
    setup = cl.auv_setup(STARTS[1])
    y, out = cl.advance(setup.y0, 0.45, 0.1, setup)
    assert np.array_equal(y, cl.step(setup.y0, 0.45, 0.1, setup))
    assert out == cl.outputs(y, 0.45, setup)


@pytest.mark.parametrize("start", STARTS)
def test_vehicle_kernel_follows_the_readable_vehicle(start) -> None:
    setup = cl.auv_setup(start)
    x_k = x_p = setup.y0[0:split.N_STATE].copy()
    worst = 0.0
    for k in range(100):
        forces = [8.0 + np.sin(0.1 * k), 0.05 * np.cos(0.2 * k), -0.3, 0.4 * np.sin(0.07 * k)]
        x_k, out_k = K.vehicle_advance(x_k, *forces, 0.05, 2, setup.vehicle, 0.0, 0.0, 0.0)
        x_p = split.vehicle_step_py(x_p, forces[0], np.array(forces[1:]), 0.05, 2, setup.vehicle)
        worst = max(worst, close(x_k, x_p), close(out_k, split.contract_outputs(x_p)))
    assert worst < REL


@pytest.mark.parametrize("start", STARTS)
def test_controller_and_target_kernels_follow_the_readable_ones(start) -> None:
    setup = cl.auv_setup(start)
    s = (setup.vehicle, setup.path, setup.control)
    y = setup.y0.copy()
    for k in range(40):
        y = cl.closed_loop_step_py(y, 0.5, 0.05, 2, setup.pf_type, setup.vehicle, *s)
        x, gamma, eta = y[0:split.N_STATE], y[cl.I_GAMMA] + 0.3, 0.02 * k
        v = K.state_control(x, gamma, *s)
        forces, alpha3, e = split.controller_forces_py(x, gamma, *s)
        assert close(v, [*forces, alpha3, *e]) < REL
        g_k = K.target_advance(gamma, eta, x, 0.4, 0.05, 2, *s)
        g_p = split.target_advance_py(gamma, eta, x, 0.4, 0.1, 0.05, cl.PF_TYPE_I, *s)
        assert close(g_k, g_p) < REL
