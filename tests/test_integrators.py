"""The model-exchange integrators (cosim/fmi/integrators.py) on plain ODEs, no FMU: RK4 and
Dormand-Prince 5(4) against exact solutions, state events located to `event_tolerance`,
time events hit exactly, step events, a blow-up reported with the state's name."""
from __future__ import annotations

import math
from typing import Callable

import numpy as np
import pytest

from cosim.fmi.integrators import (IntegrationError, IntegratorOptions, OdeSystem, Rk4Integrator,
                                   make_integrator)


class PlainOde:
    """x' = f(t, x) with indicators g(t, x) and an event handler reset(t, x, why) -> x, as an
    OdeSystem.  Records every event as (t, why, x at the event)."""

    def __init__(self, f: Callable, x0, g: Callable | None = None, n_indicators: int = 0,
                 reset: Callable | None = None, time_events=(), step_event_after: float = math.inf):
        self.f, self.g, self.reset = f, g, reset
        self.state_names = tuple(f"x{i}" for i in range(len(x0)))
        self.n_indicators = n_indicators
        self.time_events = sorted(time_events)
        self.step_event_after = step_event_after
        self.t, self.x = 0.0, np.array(x0, dtype=float)
        self.events: list[tuple[float, str, np.ndarray]] = []
        self.n_derivatives = 0

    def _z(self) -> np.ndarray:
        return np.asarray(self.g(self.t, self.x), dtype=float) if self.n_indicators else np.zeros(0)

    def _next_time_event(self, after: float) -> float:
        return next((te for te in self.time_events if te > after), math.inf)

    def integrator(self, **options) -> Rk4Integrator:
        integ = make_integrator(self, IntegratorOptions(**options))
        integ.start(self.x, self._z(), self._next_time_event(-math.inf))
        return integ

    # OdeSystem
    def set_point(self, t: float, x: np.ndarray) -> None:
        self.t, self.x = t, np.array(x, dtype=float)

    def derivatives(self, t: float, out: np.ndarray) -> None:
        self.n_derivatives += 1
        out[:] = self.f(self.t, self.x)

    def indicators(self, t: float, out: np.ndarray) -> None:
        out[:] = self._z()

    def completed_step(self, t: float) -> bool:
        if self.t >= self.step_event_after:
            self.step_event_after = math.inf
            return True
        return False

    def event(self, t: float, why: str, x: np.ndarray, z: np.ndarray) -> float:
        assert t == self.t        # the integrator moved the system to the event first
        self.events.append((t, why, self.x.copy()))
        if self.reset is not None:
            self.x = np.array(self.reset(t, self.x, why), dtype=float)
        x[:] = self.x
        z[:] = self._z()
        return self._next_time_event(t)


def run(ode: PlainOde, integ: Rk4Integrator, stop: float, h: float) -> tuple[np.ndarray, np.ndarray]:
    """Communication points t_k = k h (never accumulated) and the states there."""
    n = round(stop / h)
    xs = [integ.x.copy()]
    for k in range(n):
        integ.advance(k * h, h)
        assert ode.t == pytest.approx((k + 1) * h, abs=1e-12)   # each step lands on t + h
        xs.append(integ.x.copy())
    return np.arange(n + 1) * h, np.array(xs)


def rk4_gain(z: complex) -> complex:
    """RK4's amplification factor per step of x' = lambda x, z = lambda dt."""
    return 1 + z + z ** 2 / 2 + z ** 3 / 6 + z ** 4 / 24


def test_plain_ode_is_an_ode_system():
    ode: OdeSystem = PlainOde(lambda t, x: -x, [1.0])
    assert ode.state_names == ("x0",) and ode.n_indicators == 0


# -- RK4 ----------------------------------------------------------------------------------

def test_rk4_decay_is_rk4_exactly_and_fourth_order():
    """x' = -k x: after n equal sub-steps x = R(-k dt)^n, R RK4's gain; h = 0.1 s with
    internal_step 0.03 s gives ceil(0.1 / 0.03) = 4 sub-steps of 0.025 s landing on t + h."""
    k = 2.0
    ode = PlainOde(lambda t, x: -k * x, [1.0])
    t, x = run(ode, ode.integrator(internal_step=0.03), 3.0, 0.1)
    expected = rk4_gain(-k * 0.025).real ** (4 * np.arange(len(t)))
    assert np.allclose(x[:, 0], expected, rtol=1e-13, atol=0)
    errors = []
    for dt in (0.02, 0.01):
        ode = PlainOde(lambda t, x: -k * x, [1.0])
        t, x = run(ode, ode.integrator(internal_step=dt), 3.0, 0.1)
        errors.append(np.abs(x[:, 0] - np.exp(-k * t)).max())
    assert errors[1] < 1e-9
    assert 15.0 < errors[0] / errors[1] < 17.0          # halving the step: 2^4


def test_rk4_harmonic_oscillator_energy_decays_as_rk4_predicts():
    """x'' = -w^2 x, one period per second: RK4 loses energy by |R(i w dt)|^2 per sub-step,
    10 periods at 0.01 s lose 8.7e-7 of it; the phase stays on cos(w t)."""
    w = 2 * math.pi
    ode = PlainOde(lambda t, s: np.array([s[1], -w * w * s[0]]), [1.0, 0.0])
    t, s = run(ode, ode.integrator(internal_step=0.01), 10.0, 0.1)
    energy = (s[:, 1] / w) ** 2 + s[:, 0] ** 2
    predicted = abs(rk4_gain(1j * w * 0.01)) ** (2 * 10 * np.arange(len(t)))
    assert np.allclose(energy, predicted, rtol=1e-11, atol=0)
    assert 8e-7 < 1 - energy[-1] < 1e-6 and np.all(np.diff(energy) < 0)
    assert np.abs(s[:, 0] - np.cos(w * t)).max() < 1e-5


def test_rk4_time_dependent_rhs_evaluates_every_stage_at_its_time():
    """x' = 3 t^2 (x = t^3): RK4 is exact for it only with each stage at its own time."""
    ode = PlainOde(lambda t, x: np.array([3 * t * t]), [0.0])
    t, x = run(ode, ode.integrator(internal_step=0.03), 2.0, 0.1)
    assert np.allclose(x[:, 0], t ** 3, rtol=0, atol=1e-13)


# -- Dormand-Prince 5(4) ------------------------------------------------------------------

def test_dopri5_meets_its_tolerance_and_takes_big_steps():
    k = 2.0
    tight = PlainOde(lambda t, x: -k * x, [1.0])
    t, x = run(tight, tight.integrator(method="dopri5", rtol=1e-10, atol=1e-12, internal_step=1.0), 3.0, 0.5)
    err_tight = np.abs(x[:, 0] - np.exp(-k * t)).max()
    loose = PlainOde(lambda t, x: -k * x, [1.0])
    t, x = run(loose, loose.integrator(method="dopri5", rtol=1e-4, atol=1e-6, internal_step=1.0), 3.0, 0.5)
    err_loose = np.abs(x[:, 0] - np.exp(-k * t)).max()
    assert err_tight < 1e-9 < err_loose < 1e-4
    assert loose.n_derivatives < tight.n_derivatives < 4 * 300    # RK4 at 0.01 s: 4 per sub-step


def test_dopri5_harmonic_oscillator_energy():
    w = 2 * math.pi
    ode = PlainOde(lambda t, s: np.array([s[1], -w * w * s[0]]), [1.0, 0.0])
    t, s = run(ode, ode.integrator(method="dopri5", rtol=1e-10, atol=1e-12), 10.0, 0.1)
    energy = (s[:, 1] / w) ** 2 + s[:, 0] ** 2
    assert np.abs(energy - 1.0).max() < 1e-8
    assert np.abs(s[:, 0] - np.cos(w * t)).max() < 1e-8


# -- events -------------------------------------------------------------------------------

G = 9.81  # m/s^2


def bouncing_ball(restitution: float = 0.8, h0: float = 1.0) -> PlainOde:
    """h' = v, v' = -g; at h = 0 going down, v -> -e v (h mirrored to stay above ground)."""
    def reset(t, s, why):
        assert why == "state event"
        return [abs(s[0]), -restitution * s[1]]
    return PlainOde(lambda t, s: np.array([s[1], -G]), [h0, 0.0], g=lambda t, s: [s[0]], n_indicators=1,
                    reset=reset)


def ball_impacts(n: int, restitution: float = 0.8, h0: float = 1.0) -> np.ndarray:
    t1 = math.sqrt(2 * h0 / G)
    v = G * t1
    times = [t1]
    for _ in range(n - 1):
        v *= restitution
        times.append(times[-1] + 2 * v / G)
    return np.array(times)


@pytest.mark.parametrize("method", ["rk4", "dopri5"])
@pytest.mark.parametrize("tol", [1e-4, 1e-7, 1e-12])
def test_state_event_located_to_event_tolerance(method, tol):
    """Free fall is a quadratic, which RK4 and Dormand-Prince integrate exactly: the impact
    found is the first bisection point past the true one, at most `tol` later."""
    ode = bouncing_ball()
    run(ode, ode.integrator(method=method, event_tolerance=tol, internal_step=0.01), 2.5, 0.1)
    found = np.array([t for t, why, _ in ode.events])
    exact = ball_impacts(len(found))
    assert len(found) == 4 and all(why == "state event" for _, why, _ in ode.events)
    assert 0.0 <= found[0] - exact[0] <= tol + 1e-14
    # later impacts inherit the earlier ones' lateness (a few tol each), nothing more
    assert np.abs(found - exact).max() < 50 * tol + 1e-12
    assert all(abs(s[0]) < 10 * G * tol + 1e-12 for _, _, s in ode.events)   # h at the event ~ 0


@pytest.mark.parametrize("method", ["rk4", "dopri5"])
def test_sawtooth_state_events_with_a_state_reset(method):
    """x' = -x from 1, reset to 1 each time it falls through 0.5: events at k ln 2."""
    ode = PlainOde(lambda t, x: -x, [1.0], g=lambda t, x: [x[0] - 0.5], n_indicators=1,
                   reset=lambda t, x, why: [1.0])
    t, x = run(ode, ode.integrator(method=method, rtol=1e-10, atol=1e-12), 3.0, 0.1)
    found = np.array([e[0] for e in ode.events])
    assert np.abs(found - math.log(2) * np.arange(1, 5)).max() < 1e-9
    k = np.floor(t / math.log(2.0) + 1e-12)
    assert np.abs(x[:, 0] - np.exp(-(t - k * math.log(2.0)))).max() < 1e-9


@pytest.mark.parametrize("method", ["rk4", "dopri5"])
def test_time_events_are_hit_exactly(method):
    """x' = 1 with x jumping by +1 at t = 0.3 (a communication point) and 0.555 s (between
    sub-steps): each event at exactly its time, x exact (RK4 is exact on a line)."""
    ode = PlainOde(lambda t, x: np.ones(1), [0.0], reset=lambda t, x, why: x + 1.0, time_events=(0.3, 0.555))
    t, x = run(ode, ode.integrator(method=method, internal_step=0.01), 1.0, 0.1)
    assert [(e[0], e[1]) for e in ode.events] == [(0.3, "time event"), (0.555, "time event")]
    assert ode.events[0][2][0] == pytest.approx(0.3, abs=1e-14)
    assert ode.events[1][2][0] == pytest.approx(1.555, abs=1e-14)
    assert np.allclose(x[:, 0], t + (t >= 0.3 - 1e-9) + (t > 0.555), rtol=0, atol=1e-13)


def test_step_event_is_handled_at_the_end_of_its_sub_step():
    ode = PlainOde(lambda t, x: -x, [1.0], step_event_after=0.425)
    run(ode, ode.integrator(internal_step=0.01), 1.0, 0.1)
    assert [(round(e[0], 12), e[1]) for e in ode.events] == [(0.43, "step event")]


def test_indicator_of_time_alone_with_no_states():
    """No states: a sign change of z = t - 0.37 is still located by bisection."""
    ode = PlainOde(lambda t, x: np.zeros(0), [], g=lambda t, x: [t - 0.37], n_indicators=1)
    run(ode, ode.integrator(internal_step=0.01, event_tolerance=1e-9), 1.0, 0.1)
    [(t_event, why, _)] = ode.events
    assert why == "state event" and 0.0 <= t_event - 0.37 <= 1e-9 + 1e-15


# -- failures -----------------------------------------------------------------------------

@pytest.mark.filterwarnings("ignore::RuntimeWarning")   # the overflow itself
def test_blow_up_names_the_state_and_the_sub_step():
    """x' = x^2 from 1 blows up at t = 1 s; RK4 at 0.01 s overflows a few sub-steps later."""
    ode = PlainOde(lambda t, x: x * x, [1.0])
    integ = ode.integrator(internal_step=0.01)
    with pytest.raises(IntegrationError, match=r"state is not finite after the RK4 sub-step from t = 1\.0\d* s to 1\.0\d* s: x0 = inf$"):
        for k in range(20):
            integ.advance(k * 0.1, 0.1)
    assert k == 10                                      # in the step from 1 s

    ode = PlainOde(lambda t, x: x * x, [1.0])
    integ = ode.integrator(method="dopri5")
    with pytest.raises(IntegrationError, match="dopri5"):
        for k in range(20):
            integ.advance(k * 0.1, 0.1)
