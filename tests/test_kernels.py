"""The compiled kernels, C (fmus/physics/ckernels.c via ckernels.py) and numba (kernels.py),
against the readable physics they restate: the same numbers to round-off over many
communication steps, for every entry point the FMUs call, every path family (offsets
included), an ocean current and a navigation error.  With numba off (CPF_KERNELS=python) the
"numba" side is kernels.py's tuple code run by Python, still compared with the NumPy statement
of the equations."""
from __future__ import annotations

import math

import numpy as np
import pytest

from fmus.physics import _jit
from fmus.physics import cbuild
from fmus.physics import closed_loop as cl
from fmus.physics import path as P
from fmus.physics import split
from fmus.physics.path_build import pack_path

REL = 1e-12
PAPER_AUV2 = {"z0": -5.0, "init_x": 5.0, "init_y": -15.0, "init_z": 0.0}  # scenarios/paper-fig5.toml
STARTS = [
    PAPER_AUV2,
    {**PAPER_AUV2, "pf_type": cl.PF_TYPE_I, "init_eta": 0.05, "init_u": 0.4, "init_yaw": 0.7},
    {"init_x": -14.0, "init_y": -14.0, "init_u": 0.5, "init_roll": 0.1, "init_pitch": -0.05, "init_yaw": 0.3,
     "init_r": 0.02, "mass": 35.0, "k_roll": 0.0},
]
GAINS = {"v_L": 0.8, "delta1": -1.0, "k_e": 40.0}  # docs/paths.md, for the arc-length families
LAWN = {"path": "lawnmower", "n_legs": 4, "leg_length": 150.0, "leg_spacing": 50.0, "turn_radius": 25.0,
        "turn_transition": 10.0, "path_x0": 10.0, "path_y0": -5.0, "path_heading": 0.4}
FAMILIES = {
    "helix": {},
    "line-offset": {"path": "line", "path_heading": -0.7, "offset_cross": -6.0, "offset_along": 4.0, **GAINS},
    "circle-offset": {"path": "circle", "circle_radius": 35.0, "offset_cross": 8.0, "offset_along": -3.0, **GAINS},
    "lawnmower-offset": {**LAWN, "offset_cross": 12.0, "offset_along": 5.0, "first_turn": -1, **GAINS},
    "waypoints": {"path": "waypoints", "path_waypoints": "0,0,0; 60,20,0; 120,-10,5; 180,30,5; 240,0,0", **GAINS},
}
PATH_KEYS = {"path", "path_x0", "path_y0", "path_heading", "circle_radius", "circle_direction", "leg_length",
             "leg_spacing", "n_legs", "turn_radius", "turn_transition", "first_turn", "offset_along", "offset_cross",
             "path_waypoints", "z0"}
# A current (N, E, D m/s) and a navigation error (m): what env carries over a step.
ENV = np.array([0.15, -0.08, 0.0, 0.6, -0.4, 0.1])


@pytest.fixture(params=["c", "numba"])
def K(request, monkeypatch):
    """The kernels of one backend, also made the ones closed_loop and split call."""
    if request.param == "c":
        if cbuild.compiler() is None and not cbuild.library_path().exists():
            pytest.skip("no C compiler")
        from fmus.physics import ckernels as module
    else:
        from fmus.physics import kernels as module
    monkeypatch.setattr(_jit, "_compiled", module)
    monkeypatch.setattr(cl, "JIT_ENABLED", True)
    monkeypatch.setattr(split, "JIT_ENABLED", True)
    return module


def close(a, b) -> float:
    """Largest |a - b| relative to max(1, |b|), element-wise."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    assert a.shape == b.shape
    assert np.all(np.isfinite(a)) and np.all(np.isfinite(b))
    return float(np.max(np.abs(a - b) / np.maximum(1.0, np.abs(b))))


def start_on(params: dict, back: float = 3.0) -> dict:
    """Initial state `back` m behind p_d(0), heading along the path at v_L (docs/paths.md)."""
    pd, pd1, _, _ = P.path_point(0.0, pack_path({k: v for k, v in params.items() if k in PATH_KEYS}))
    yaw = math.atan2(pd1[1], pd1[0])
    return {**params, "init_x": pd[0] - back * math.cos(yaw), "init_y": pd[1] - back * math.sin(yaw),
            "init_z": pd[2], "init_yaw": yaw, "init_u": params.get("v_L", 0.5)}


def closed_loop_worst(K, setup: cl.AuvSetup, env: np.ndarray, steps: int) -> tuple[float, np.ndarray]:
    """Largest difference of state and outputs, kernel against readable, over `steps` steps."""
    n, dt = cl.sub_steps(0.1, setup.internal_step)
    args = (setup.pf_type, setup.vehicle, setup.vehicle, setup.path, setup.control, env)
    y_k, y_p, worst = setup.y0[0:cl.N_CLOSED].copy(), setup.y0[0:cl.N_CLOSED].copy(), 0.0
    for k in range(steps):
        v_r = 0.5 - 0.1 * np.sin(0.05 * k)
        y_k, out_k = K.closed_loop_advance(y_k, v_r, dt, n, *args)
        y_p = cl.closed_loop_step_py(y_p, v_r, dt, n, *args)
        out_p = readable_outputs(y_p, v_r, setup, env)
        worst = max(worst, close(y_k, y_p), close(out_k, out_p),
                    close(K.closed_loop_outputs(y_k, v_r, setup.vehicle, setup.path, setup.control, env), out_k))
    return worst, y_p


def readable_outputs(y: np.ndarray, v_r: float, setup: cl.AuvSetup, env: np.ndarray) -> list[float]:
    """outputs_py at y seeing env: the state carries it in its mission slots (current, estimate)."""
    if not np.any(env):
        return cl.outputs_py(y, v_r, setup)
    m = np.zeros(cl.N_MISSION)
    m[cl.M_SPEED - cl.N_CLOSED] = math.hypot(env[0], env[1])
    m[cl.M_DIR - cl.N_CLOSED] = math.atan2(env[1], env[0])
    m[cl.M_NAV - cl.N_CLOSED:cl.M_NAV - cl.N_CLOSED + 3] = y[0:3] + env[3:6]
    y_ext = np.concatenate([y, m])
    out = cl.outputs_py(y_ext, v_r, setup)
    assert close(cl.env_of(y_ext), env) < 1e-12  # the readable side sees the same env
    return out


@pytest.mark.parametrize("start", STARTS)
def test_closed_loop_kernel_follows_the_readable_closed_loop(K, start) -> None:
    setup = cl.auv_setup(start)
    worst, y_p = closed_loop_worst(K, setup, cl.ENV_ZERO, 150)  # 15 s: the vehicle turns onto its path
    assert worst < REL
    assert close(y_p, setup.y0) > 1e-3  # it moved


@pytest.mark.parametrize("family", sorted(FAMILIES))
@pytest.mark.parametrize("env", ["still", "current+navigation"])
def test_closed_loop_kernel_on_every_family_current_and_navigation(K, family, env) -> None:
    setup = cl.auv_setup(start_on(FAMILIES[family]))
    worst, y_p = closed_loop_worst(K, setup, ENV if env != "still" else cl.ENV_ZERO, 80)
    assert worst < REL
    assert np.linalg.norm(y_p[0:3] - setup.y0[0:3]) > 0.5  # it flew (8 s)


def test_the_fmu_entry_points_are_the_kernels(K) -> None:
    """advance (CpfAuv) = closed_loop_step + outputs, bit for bit, on either backend."""
    setup = cl.auv_setup(STARTS[1])
    y, out = cl.advance(setup.y0, 0.45, 0.1, setup)
    assert np.array_equal(y, cl.step(setup.y0, 0.45, 0.1, setup))
    assert list(out) == cl.outputs(y, 0.45, setup)


@pytest.mark.parametrize("start", STARTS)
def test_vehicle_kernel_follows_the_readable_vehicle(K, start) -> None:
    setup = cl.auv_setup(start)
    x_k = x_p = setup.y0[0:split.N_STATE].copy()
    worst = 0.0
    for k in range(100):
        forces = [8.0 + np.sin(0.1 * k), 0.05 * np.cos(0.2 * k), -0.3, 0.4 * np.sin(0.07 * k)]
        current = (0.1 * np.cos(0.03 * k), -0.05, 0.01) if k % 2 else (0.0, 0.0, 0.0)
        x_k, out_k = K.vehicle_advance(x_k, *forces, 0.05, 2, setup.vehicle, *current)
        x_p = split.vehicle_step_py(x_p, forces[0], np.array(forces[1:]), 0.05, 2, setup.vehicle, current)
        worst = max(worst, close(x_k, x_p), close(out_k, split.contract_outputs(x_p)))
    assert worst < REL


@pytest.mark.parametrize("family", sorted(FAMILIES))
def test_controller_target_and_error_kernels_follow_the_readable_ones(K, family) -> None:
    setup = cl.auv_setup(start_on({**FAMILIES[family], "pf_type": cl.PF_TYPE_I}))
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
        assert close(K.true_errors(x, gamma, setup.path), split.true_errors_py(x, gamma, setup.path)) < REL


def test_the_bound_c_stepper_is_closed_loop_advance_bit_for_bit_and_keeps_the_previous_state():
    """ckernels.closed_loop_stepper (CpfAuv's step with the C backend): the same bytes as
    closed_loop_advance step after step, fed its own output or a foreign array; the state it
    returned one call earlier is still intact (an FMU keeps it for a failed step)."""
    if cbuild.compiler() is None and not cbuild.library_path().exists():
        pytest.skip("no C compiler")
    from fmus.physics import ckernels as C
    setup = cl.auv_setup(start_on({"pf_type": 1, "v_L": 0.4}))
    n, dt = cl.sub_steps(0.1, setup.internal_step)
    args = (setup.pf_type, setup.vehicle, setup.vehicle, setup.path, setup.control, ENV)
    step = C.closed_loop_stepper(dt, n, *args)
    y_ref = y_bound = setup.y0[0:cl.N_CLOSED].copy()
    previous = None
    for k in range(40):
        v_r = 0.5 - 0.1 * np.sin(0.05 * k)
        y_ref, out_ref = C.closed_loop_advance(y_ref, v_r, dt, n, *args)
        if k == 20:   # a copy, not the stepper's own buffer: the other path
            y_bound = y_bound.copy()
        kept = None if previous is None else previous.copy()
        y_bound, out_bound = step(y_bound, v_r)
        assert y_bound.tobytes() == y_ref.tobytes() and np.array(out_bound).tobytes() == out_ref.tobytes(), k
        if kept is not None:
            assert previous.tobytes() == kept.tobytes(), k
        previous = y_bound
