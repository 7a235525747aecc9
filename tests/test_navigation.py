"""Navigation (fmus/physics/environment.py, closed_loop.py): the controller acts on an estimate;
fixes carry seeded Gaussian noise of the stated sigma, dead reckoning between fixes drifts by
-current x time (it knows only the water-relative velocity), and a run is reproducible."""
from __future__ import annotations

import math

import numpy as np
import pytest

from fmus.physics import closed_loop as cl
from tests.test_paths import FAMILIES, GAINS, start_on

NAMES = cl.OUTPUT_NAMES


def fly(extra: dict, steps: int, name: str = "line") -> np.ndarray:
    """Output rows (OUTPUTS order) after each 0.1 s step of the composite AUV.  Every fix jumps
    the estimate and the (unsaturated) law answers with a torque spike: RK4 sub-steps of 0.02 s,
    as docs/paths.md advises with noisy fixes (0.05 s diverges after ~750 s at sigma 0.5 m, 1 Hz)."""
    setup = cl.auv_setup(start_on({**FAMILIES[name], **GAINS, "path_heading": 0.3, "internal_step": 0.02, **extra}))
    y, rows = setup.y0, []
    for _ in range(steps):
        y, out = cl.advance(y, 0.8, 0.1, setup)
        rows.append(out)
    return np.array(rows)


def col(rows: np.ndarray, name: str) -> np.ndarray:
    return rows[:, NAMES.index(name)]


def test_fix_errors_have_the_stated_sigma_and_are_seeded() -> None:
    sigma, steps = 0.5, 20000
    rows = fly({"nav_fix_period": 1.0, "nav_fix_sigma": sigma, "nav_seed": 11}, steps)  # 2000 fixes
    at_fix = (np.arange(1, steps + 1) % 10) == 0  # t = 1, 2, ... s: the estimate is a fix
    ex, ey = (col(rows, "x_nav") - col(rows, "x"))[at_fix], (col(rows, "y_nav") - col(rows, "y"))[at_fix]
    for err in (ex, ey):  # the std of a 2000-sample std is 1.6 %: 5 % is 3 of them
        assert np.std(err) == pytest.approx(sigma, rel=0.05) and abs(np.mean(err)) < 0.07 * sigma
    assert abs(np.corrcoef(ex, ey)[0, 1]) < 0.07 and abs(np.corrcoef(ex[:-1], ex[1:])[0, 1]) < 0.07
    assert np.max(np.abs(col(rows, "z_nav") - col(rows, "z"))[at_fix]) < 1e-12  # the depth gauge is exact
    again = fly({"nav_fix_period": 1.0, "nav_fix_sigma": sigma, "nav_seed": 11}, 300)
    other = fly({"nav_fix_period": 1.0, "nav_fix_sigma": sigma, "nav_seed": 12}, 300)
    assert np.array_equal(again, rows[:300]) and not np.allclose(other, rows[:300])


def test_dead_reckoning_drifts_by_the_current_between_fixes() -> None:
    """No fix noise, fixes every 10 s, a 0.2 m/s current: the estimate's error grows as
    -v_c x (time since the last fix) on a straight leg (Euler is exact at constant R nu)."""
    current = 0.2, 2.0
    v_c = np.array([current[0] * math.cos(current[1]), current[0] * math.sin(current[1])])
    rows = fly({"nav_fix_period": 10.0, "current_speed": current[0], "current_direction": current[1]}, 3000)
    t = np.arange(1, 3001) * 0.1
    err = np.stack([col(rows, "x_nav") - col(rows, "x"), col(rows, "y_nav") - col(rows, "y")], axis=1)
    since = np.round(t % 10.0, 9)
    late = t > 150.0
    expected = -since[:, None] * v_c
    assert np.max(np.abs(err[late] - expected[late])) < 0.05  # 2.5 % of the 2 m drift: Euler while it turns back
    assert np.max(np.abs(err[late & (since == 0.0)])) < 1e-12  # at a fix: exact (sigma 0)
    assert np.max(np.linalg.norm(err[late], axis=1)) == pytest.approx(0.2 * 9.9, abs=0.02)


def test_the_controller_follows_the_estimate_and_noise_explains_the_error() -> None:
    """Fixes every 1 s with sigma 0.5 m: the true cross-track error grows from 0 to a spread the
    noise explains (the controller steers the estimate onto the path; the vehicle's inertia
    averages the fixes, so below sigma), e stays bounded."""
    still = fly({}, 3000)
    noisy = fly({"nav_fix_period": 1.0, "nav_fix_sigma": 0.5, "nav_seed": 3}, 3000)
    late = slice(1000, None)
    ct0, ct = col(still, "cross_track")[late], col(noisy, "cross_track")[late]
    assert np.std(ct0) < 1e-3
    assert 0.1 * 0.5 < np.std(ct) < 0.5 and abs(np.mean(ct)) < 0.1
    assert np.max(col(noisy, "e_norm")[late]) < 3.0
