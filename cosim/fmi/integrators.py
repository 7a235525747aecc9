"""Integrators for model exchange: a system of ODEs with events, stepped over one
communication step at a time.  No FMI here: the integrator sees an `OdeSystem` only (an
FMI 2.0 model-exchange instance is one, a plain ODE in a test is another).

Over each communication step [t, t + h]: time events split it and are hit exactly; between
them, either fixed-step classical RK4 (n = ceil(length / internal_step) equal sub-steps
landing on the segment's end) or adaptive Dormand-Prince 5(4) (per-state tolerances, at most
internal_step).  Every accepted point ends with `completed_step` (a step event runs the
event handling there).  A state event (a sign change of an event indicator over an accepted
step) is located by bisection, each trial point one RK4 step from the step's start, to
within `event_tolerance` s; the event is handled just after the crossing and integration
goes on from there.  A non-finite state raises IntegrationError naming the states.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol, Sequence

import numpy as np

# Start-value name that sets the RK4 sub-step of a model-exchange instance (when the FMU has
# no variable of that name), so a scenario reads the same for the CS and ME build of a model.
INTERNAL_STEP = "internal_step"
# Start values a model-exchange instance takes as integrator settings (not FMU variables).
INTEGRATOR_KEYS = (INTERNAL_STEP, "solver", "rtol", "atol", "event_tolerance")


@dataclass(frozen=True)
class IntegratorOptions:
    """How the master integrates a model-exchange instance (ignored for co-simulation)."""
    internal_step: float = 0.01        # s: RK4 sub-step; for dopri5 the largest step
    max_event_iterations: int = 100    # fmi2NewDiscreteStates calls per event before giving up
    method: str = "rk4"                # "rk4" (fixed step) or "dopri5" (adaptive, error controlled)
    rtol: float = 1e-6                 # dopri5: relative and absolute tolerance per state
    atol: float = 1e-8
    event_tolerance: float = 1e-10     # s: width of the bracket a state event is located in

    def __post_init__(self):
        if self.method not in ("rk4", "dopri5"):
            raise ValueError(f"solver: expected 'rk4' or 'dopri5', got {self.method!r}")
        if not (self.rtol > 0 and self.atol > 0):
            raise ValueError(f"rtol and atol must be > 0, got {self.rtol!r}, {self.atol!r}")
        if not (math.isfinite(self.internal_step) and self.internal_step > 0):
            raise ValueError(f"internal_step: expected a finite step > 0 s, got {self.internal_step!r}")
        if not (math.isfinite(self.event_tolerance) and self.event_tolerance > 0):
            raise ValueError(f"event_tolerance: expected a finite time > 0 s, got {self.event_tolerance!r}")
        if self.max_event_iterations < 1:
            raise ValueError(f"max_event_iterations: expected >= 1, got {self.max_event_iterations!r}")


class IntegrationError(RuntimeError):
    """The integration itself failed (a non-finite state, a step-size underflow); the
    caller adds who failed and at which communication point."""


class OdeSystem(Protocol):
    """x' = f(t, x) with event indicators z(t, x), as the integrators drive it: they own the
    state vector and move the system to each point they evaluate (`set_point`); the other
    calls act at the point last set."""

    @property
    def state_names(self) -> Sequence[str]: ...

    @property
    def n_indicators(self) -> int: ...

    def set_point(self, t: float, x: np.ndarray) -> None:
        """Move the system to time t with states x."""

    def derivatives(self, t: float, out: np.ndarray) -> None:
        """dx/dt at the current point into `out` (t, the current time, for messages)."""

    def indicators(self, t: float, out: np.ndarray) -> None:
        """The event indicators at the current point into `out`."""

    def completed_step(self, t: float) -> bool:
        """The current point is accepted; True when the system asks for an event there."""

    def event(self, t: float, why: str, x: np.ndarray, z: np.ndarray) -> float:
        """Handle an event at the current point (`why`: 'time event', 'state event', 'step
        event'); write the states and indicators after it into x and z; return the time of
        the next time event (math.inf: none)."""


class Rk4Integrator:
    """Fixed-step classical RK4 with time events, step events and located state events."""

    def __init__(self, system: OdeSystem, options: IntegratorOptions):
        self.system, self.options = system, options
        nx, nz = len(system.state_names), system.n_indicators
        self._nx, self._nz = nx, nz
        self.x = np.zeros(nx)                    # the states at the last accepted point
        self._xs = np.zeros(nx)                  # a stage's state
        self._K = np.zeros((4, nx))              # k1..k4 as rows: one dot product combines them
        self._k = list(self._K)
        self._weights = (0.0, np.zeros(4))       # (dt, dt/6 * (1, 2, 2, 1))
        self.z = np.zeros(nz)                    # the indicators at the current point
        self._z_prev = np.zeros(nz)              # ... at the last accepted point
        self.next_event = math.inf
        self.t_system = -math.inf                # the latest time the system was advanced to

    def start(self, x: np.ndarray, z: np.ndarray, next_event: float) -> None:
        """The system's states, indicators and next time event after its initialisation."""
        self.x[:] = x
        self.z[:] = z
        self._z_prev[:] = z
        self.next_event = next_event

    # -- one communication step -----------------------------------------------------------
    def advance(self, time: float, step: float) -> None:
        """Integrate from `time` to `time + step`, time events splitting the step.

        A time event within rounding of a point (a step's end: 10 x 0.3 s is 2.9999999999999996,
        the event 3 s) is handled at the FMU's event time, never before it; the system's clock
        then stays there until the master's times pass it (no time going back by rounding)."""
        t_end = time + step
        eps = 1e-12 * max(1.0, abs(t_end))
        t, at_t = time, False     # the system's time may differ from `time` by rounding: set it
        if abs(time - self.t_system) <= eps:
            t = max(time, self.t_system)
        while t < t_end - eps:
            if self.next_event <= t + eps:        # due now
                at = t
                t = max(t, self.next_event)
                self._event_at(t, at if at_t else None, "time event")
                at_t = True
                continue
            seg_end, time_event = t_end, False
            if self.next_event <= t_end + eps:
                seg_end, time_event = min(self.next_event, t_end), True
            t = self._segment(t, seg_end, at_t)
            at_t = True
            if t >= seg_end - eps:
                t = seg_end
                if time_event:
                    t = max(seg_end, self.next_event)
                    self._event_at(t, seg_end, "time event")
        self.t_system = max(t, self.t_system)

    def _event_at(self, t: float, at: float | None, why: str) -> None:
        """A time event at t; the system, at time `at` (None: not set yet), moved there first."""
        if at != t:
            self.system.set_point(t, self.x)
        self._event(t, why)

    def _segment(self, t: float, seg_end: float, at_t: bool) -> float:
        """Equal RK4 sub-steps from t to seg_end, or up to the first state event (located and
        handled): returns the time reached."""
        n = max(1, math.ceil((seg_end - t) / self.options.internal_step - 1e-9))
        dt = (seg_end - t) / n
        watch = self._nz > 0
        for i in range(n):
            t0 = t + i * dt
            t1 = seg_end if i == n - 1 else t + (i + 1) * dt
            x0 = self.x.copy() if watch else None
            self._rk4(t0, t1, at_t or i > 0)
            if watch and self._crossed(t1):
                t_r = self._locate(t0, x0, t1)
                self._completed(t_r)
                self._event(t_r, "state event")
                return t_r
            if self._completed(t1):
                self._event(t1, "step event")
        return seg_end

    # -- the pieces -----------------------------------------------------------------------
    def _rk4(self, t0: float, t1: float, at_t0: bool) -> None:
        """One classical RK4 step of the states from t0 to t1; leaves the system at t1 with the
        new states.  `at_t0`: the system is already at (t0, x), the end of the previous step."""
        dt = t1 - t0
        system, x, xs, (k1, k2, k3, k4) = self.system, self.x, self._xs, self._k
        half = t0 + 0.5 * dt
        if not at_t0:
            system.set_point(t0, x)
        system.derivatives(t0, k1)
        for stage_t, k, k_prev, a in ((half, k2, k1, 0.5), (half, k3, k2, 0.5), (t1, k4, k3, 1.0)):
            np.multiply(k_prev, a * dt, out=xs)
            xs += x
            system.set_point(stage_t, xs)
            system.derivatives(stage_t, k)
        if self._nx:
            if abs(self._weights[0] - dt) > 1e-13 * dt:  # not for a rounding-level change
                self._weights = (dt, np.array([1.0, 2.0, 2.0, 1.0]) * (dt / 6.0))
            np.dot(self._weights[1], self._K, out=xs)
            x += xs
            if not math.isfinite(np.dot(x, x)) and not np.isfinite(x).all():
                raise IntegrationError(f"state is not finite after the RK4 sub-step from t = {t0:.9g} s to "
                                       f"{t1:.9g} s: {self._bad(x)}")
        system.set_point(t1, x)

    def _bad(self, x: np.ndarray) -> str:
        names = self.system.state_names
        return ", ".join(f"{names[i]} = {float(x[i])!r}" for i in np.flatnonzero(~np.isfinite(x)))

    def _crossed(self, t1: float) -> bool:
        """Read the indicators at the current point: has any changed sign since the last
        accepted point?  (Before `completed_step`, which only sees accepted points.)"""
        if not self._nz:
            return False
        self.system.indicators(t1, self.z)
        return bool(np.any((self.z > 0) != (self._z_prev > 0)))

    def _locate(self, t0: float, x0: np.ndarray, t1: float) -> float:
        """Bisect [t0, t1] for the first sign change of an indicator, each trial point one RK4
        step from (t0, x0); leave the system just after it, at (t_r, x(t_r)), and return t_r.
        The system is at (t1, x1), past the crossing, when called."""
        left, right, x_right = t0, t1, self.x.copy()
        tol = max(self.options.event_tolerance, 4e-16 * abs(t1))
        while right - left > tol:
            mid = 0.5 * (left + right)
            self.x[:] = x0
            self._rk4(t0, mid, False)
            if self._crossed(mid):
                right, x_right = mid, self.x.copy()
            else:
                left = mid
        self.x[:] = x_right
        self.system.set_point(right, self.x)
        self._crossed(right)   # the indicators of the point the event handling starts from
        return right

    def _completed(self, t1: float) -> bool:
        """An accepted point; True when the system asks for an event (a step event)."""
        event = self.system.completed_step(t1)
        if self._nz:
            self._z_prev[:] = self.z
        return event

    def _event(self, time: float, why: str) -> None:
        self.next_event = self.system.event(time, why, self.x, self.z)
        if self._nz:
            self._z_prev[:] = self.z


class Dopri5Integrator(Rk4Integrator):
    """Adaptive Dormand-Prince 5(4) (Hairer, Norsett, Wanner; the method of MATLAB's ode45);
    state events are located with the RK4 bisection of the base class."""

    _C = (0.0, 1 / 5, 3 / 10, 4 / 5, 8 / 9, 1.0, 1.0)
    _A = ((), (1 / 5,), (3 / 40, 9 / 40), (44 / 45, -56 / 15, 32 / 9),
          (19372 / 6561, -25360 / 2187, 64448 / 6561, -212 / 729),
          (9017 / 3168, -355 / 33, 46732 / 5247, 49 / 176, -5103 / 18656),
          (35 / 384, 0.0, 500 / 1113, 125 / 192, -2187 / 6784, 11 / 84))
    _E = (71 / 57600, 0.0, -71 / 16695, 71 / 1920, -17253 / 339200, 22 / 525, -1 / 40)  # b5 - b4

    def _derivative(self, t: float, x: np.ndarray) -> np.ndarray:
        self.system.set_point(t, x)
        out = np.empty(self._nx)
        self.system.derivatives(t, out)
        return out

    def _segment(self, t: float, t_end: float, at_t: bool) -> float:
        """From t to t_end; each accepted step ends with `completed_step` and the state-event
        test.  Returns t_end."""
        if not self._nx:   # no states: nothing to integrate, indicators can only follow time
            self._rk4(t, t_end, at_t)
            crossed = self._crossed(t_end)
            if self._completed(t_end) or crossed:
                self._event(t_end, "state event" if crossed else "step event")
            return t_end
        opts, eps = self.options, 1e-12 * max(1.0, abs(t_end))
        h = min(opts.internal_step, t_end - t)
        x = self.x.copy()
        k1 = self._derivative(t, x)
        while t < t_end - eps:
            h = min(h, t_end - t)
            x5, err, k7 = self._try(t, x, k1, h)
            scale = opts.atol + opts.rtol * np.maximum(np.abs(x), np.abs(x5))
            ratio = float(np.sqrt(np.mean((err / scale) ** 2)))
            if not math.isfinite(ratio):
                raise IntegrationError(f"state is not finite in the dopri5 step from t = {t:.9g} s (h = {h:.3g} s): "
                                       + (self._bad(x5) or "derivatives not finite"))
            if ratio <= 1.0:  # accept: the system is already at (t + h, x5) from the last stage
                t, x, k1 = self._accept(t, x, t + h, x5, k7)
            h *= min(5.0, max(0.2, 0.9 * ratio ** -0.2 if ratio > 0 else 5.0))
            h = min(h, opts.internal_step)
            if h < 1e-12 * max(1.0, abs(t)):
                raise IntegrationError(f"dopri5 step size underflow at t = {t:.9g} s")
        return t_end

    def _try(self, t: float, x: np.ndarray, k1: np.ndarray, h: float):
        """One trial step: (5th-order solution, error estimate, its derivative for FSAL)."""
        ks = [k1]
        for i in range(1, 7):
            xi = x + h * sum(a * k for a, k in zip(self._A[i], ks))
            ks.append(self._derivative(t + self._C[i] * h, xi))
        # stage 7 is evaluated at the 5th-order solution (FSAL)
        return xi, h * sum(e * k for e, k in zip(self._E, ks)), ks[6]

    def _accept(self, t0: float, x0: np.ndarray, t: float, x: np.ndarray, k: np.ndarray):
        """The accepted point (t, x), state events located and events handled: (t, x, x'(t))."""
        self.x[:] = x
        crossed = self._crossed(t)
        if crossed:
            t = self._locate(t0, x0, t)
        if self._completed(t) or crossed:
            self._event(t, "state event" if crossed else "step event")
            x = self.x.copy()   # the event may have re-initialised the states
            k = self._derivative(t, x)
        return t, x, k


def make_integrator(system: OdeSystem, options: IntegratorOptions) -> Rk4Integrator:
    """The integrator `options.method` names, over `system`."""
    return (Dopri5Integrator if options.method == "dopri5" else Rk4Integrator)(system, options)
