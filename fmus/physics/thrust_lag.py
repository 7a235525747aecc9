"""A propeller's thrust lag: the surge force follows its command through a first-order lag.

    F' = (F_cmd - F) / tau,  F_cmd held over a step h:  F(t + h) = F_cmd + (F - F_cmd) exp(-h / tau)

(the exact solution, so any step is exact).  tau is the time a propeller takes to reach about
63 % of a new thrust: its shaft's spin-up, set by the motor's torque and the propeller's
inertia; Fossen 2011, "Handbook of Marine Craft Hydrodynamics and Motion Control", 6.7
(propeller and motor dynamics, modelled there as such a first-order lag); of the order of
0.1-1 s for a REMUS-100-class thruster (our default 0.5 s is an assumption inside that range,
not a measured figure).
"""
from __future__ import annotations

import math

from .params import ParamSpec

LAG_PARAMS: tuple[ParamSpec, ...] = (
    ParamSpec("tau", 0.5, "s", "thrust time constant (first-order lag of the surge force on its command)"),
    ParamSpec("init_force", 0.0, "N", "surge force at t = 0"),
)


def lagged(force: float, command: float, h: float, tau: float) -> float:
    """The surge force after a step h with the command held (tau = 0: no lag)."""
    if tau <= 0.0:
        return command
    return command + (force - command) * math.exp(-h / tau)
