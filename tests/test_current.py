"""Ocean current (fmus/physics/environment.py; p' = R nu_r + v_c): a vehicle at rest in the water
drifts with it exactly, the Gauss-Markov current has the statistics it is built with, and the
PF error under a constant current the controller does not know settles in a ball that grows
with the current speed (the ISS property; the table goes to docs/paths.md)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from fmus.physics import closed_loop as cl
from fmus.physics import environment as env
from fmus.physics import split
from tests.test_paths import FAMILIES, GAINS, start_on


def test_a_vehicle_at_rest_in_the_water_drifts_with_the_current() -> None:
    setup = cl.auv_setup({})
    x0 = setup.y0[0:split.N_STATE].copy()
    x0[3:7] = [1.0, 0.0, 0.0, 0.0]  # level, at rest relative to the water; B = W: no force at all
    flow = (0.2, -0.1, 0.0)
    x_k, x_p = x0, x0
    for _ in range(100):
        x_k, _ = split.vehicle_advance(x_k, [0.0] * 4, 0.5, 0.05, setup.vehicle, flow)
        x_p = split.vehicle_step_py(x_p, 0.0, np.zeros(3), 0.05, 10, setup.vehicle, flow)
    assert x_k[0:3] == pytest.approx(x0[0:3] + np.array(flow) * 50.0, abs=1e-12)
    assert np.all(x_k[7:13] == 0.0) and np.array_equal(x_k, x_p)


def test_constant_current_is_the_output_and_held() -> None:
    setup = cl.auv_setup(start_on({**FAMILIES["line"], **GAINS, "current_speed": 0.25,
                                   "current_direction": math.pi / 3}))
    y = setup.y0
    names = cl.OUTPUT_NAMES
    for _ in range(10):
        y, out = cl.advance(y, 0.8, 0.1, setup)
        assert out[names.index("current_n")] == pytest.approx(0.125, abs=1e-15)
        assert out[names.index("current_e")] == pytest.approx(0.25 * math.sin(math.pi / 3), abs=1e-15)
        assert out[names.index("x_nav")] == out[names.index("x")]  # perfect navigation


def test_gauss_markov_current_has_its_statistics_and_seed() -> None:
    spec = env.CurrentSpec(speed=0.2, direction=1.0, speed_sigma=0.05, direction_sigma=0.3, tau=20.0, seed=7)
    h, n = 2.0, 40000
    speed, direction = np.empty(n), np.empty(n)
    s, d = spec.speed, spec.direction
    for k in range(n):
        speed[k], direction[k] = s, d
        s, d = env.current_next(spec, s, d, k, h)
    a = math.exp(-h / spec.tau)
    for series, mean, sigma in ((speed, 0.2, 0.05), (direction, 1.0, 0.3)):
        dev = series[1000:] - mean
        assert np.std(dev) == pytest.approx(sigma, rel=0.06)
        assert abs(np.mean(dev)) < 0.1 * sigma
        lag1 = np.corrcoef(dev[:-1], dev[1:])[0, 1]
        assert lag1 == pytest.approx(a, abs=0.01)  # exact discretisation: rho(h) = exp(-h / tau)
    again = env.current_next(spec, 0.2, 1.0, 123, h)
    assert again == env.current_next(spec, 0.2, 1.0, 123, h)
    assert again != env.current_next(env.CurrentSpec(**{**spec.__dict__, "seed": 8}), 0.2, 1.0, 123, h)
    assert env.current_next(env.CurrentSpec(speed=0.2), 0.2, 1.0, 5, h) == (0.2, 1.0)  # sigmas 0: constant


SPEEDS = (0.0, 0.1, 0.2, 0.3)


TRAILING = 31.41 * GAINS["delta1"] / GAINS["k_e"]  # e's still-water equilibrium M delta / k_e, body x (m)


def pf_ball(name: str, speed: float, direction: float, settle: float = 100.0,
            stop: float = 300.0) -> tuple[float, float, float]:
    """Over [settle, stop] s in a constant current: (max |e - M delta / k_e|, the PF error from
    its still-water equilibrium, the ball of the ISS claim; max |e|; max |cross_track|)."""
    setup = cl.auv_setup(start_on({**FAMILIES[name], **GAINS, "current_speed": speed, "current_direction": direction}))
    y, dev, e, ct = setup.y0, 0.0, 0.0, 0.0
    names = cl.OUTPUT_NAMES
    ix = [names.index(n) for n in ("e_x", "e_y", "e_z", "e_norm", "cross_track")]
    for k in range(int(stop / 0.1)):
        y, out = cl.advance(y, 0.8, 0.1, setup)
        if (k + 1) * 0.1 >= settle:
            ex, ey, ez, en, c = (out[i] for i in ix)
            dev, e, ct = max(dev, math.sqrt((ex - TRAILING) ** 2 + ey ** 2 + ez ** 2)), max(e, en), max(ct, abs(c))
    return dev, e, ct


def test_pf_error_ball_grows_with_the_current_speed(capsys) -> None:
    """Line heading north, the current from the west (across it: the hardest), and the
    lawnmower (north legs, the current across the legs and along the turns)."""
    table = {name: [pf_ball(name, v, math.pi / 2) for v in SPEEDS] for name in ("line", "lawnmower")}
    with capsys.disabled():
        print("\nPF error ball (t in [100, 300] s) against a constant cross current, gains of docs/paths.md")
        print("| current (m/s) | " + " | ".join(f"{v:.1f}" for v in SPEEDS) + " |")
        print("|---|" + "---|" * len(SPEEDS))
        for name, rows in table.items():
            for i, what in enumerate(("max abs(e - M delta/k_e) (m)", "max e_norm (m)", "max abs cross-track (m)")):
                print(f"| {name}: {what} | " + " | ".join(f"{r[i]:.3f}" for r in rows) + " |")
    for name, rows in table.items():
        dev, ct = [r[0] for r in rows], [r[2] for r in rows]
        assert dev[0] < 0.1 and ct[0] < 0.15, (name, dev, ct)  # still water: at the trailing point (turns: 5 cm)
        assert all(b > a for a, b in zip(dev, dev[1:])), (name, dev)  # the ball grows with the speed ...
        assert all(b > a for a, b in zip(ct, ct[1:])), (name, ct)
        assert dev[-1] < 2.5 and ct[-1] < 2.0, (name, dev, ct)  # ... and stays bounded
