"""Ocean current and navigation, advanced once per communication step (pure functions).

Current (Fossen 2011, "Handbook of Marine Craft Hydrodynamics and Motion Control", 8.3 and
10.3): uniform, irrotational and slowly varying, so the vehicle's equations hold for the
velocity relative to the water nu_r and only the kinematics see it, p' = R nu_r + v_c.
Speed V and direction beta (toward which the water flows, from north, clockwise) are constant
(sigmas 0) or first-order Gauss-Markov processes x' = -(x - mean)/tau + w, discretised exactly
over a step h: x_{k+1} = mean + (x_k - mean) a + sigma sqrt(1 - a^2) w_k, a = exp(-h/tau),
w_k ~ N(0, 1) (sigma is the stationary standard deviation); held over each step.

Navigation: position fixes at the first communication point at or after each j * period,
with Gaussian noise of nav_fix_sigma per horizontal axis (the depth gauge is exact); between
fixes Euler dead reckoning at the communication points from the vehicle's own water-relative
velocity, nav_{k+1} = nav_k + h R(q_k) nu_k: the estimate drifts by -v_c h per step.

Noise is drawn from numpy's PCG64 seeded by (seed, index): fix j, or current step k, so a
run is reproducible and needs no generator state (the state is a few floats).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Mapping

import numpy as np

from .params import ParamSpec

CURRENT_PARAMS: tuple[ParamSpec, ...] = (
    ParamSpec("current_speed", 0.0, "m/s", "mean ocean current speed (0: still water)"),
    ParamSpec("current_direction", 0.0, "rad", "mean direction the water flows toward, from north, clockwise"),
    ParamSpec("current_speed_sigma", 0.0, "m/s", "Gauss-Markov stationary std of the speed (0: constant)"),
    ParamSpec("current_direction_sigma", 0.0, "rad", "Gauss-Markov stationary std of the direction (0: constant)"),
    ParamSpec("current_tau", 600.0, "s", "Gauss-Markov correlation time of speed and direction"),
)
NAV_PARAMS: tuple[ParamSpec, ...] = (
    ParamSpec("nav_fix_period", 0.0, "s", "period of the position fixes (0: perfect navigation)"),
    ParamSpec("nav_fix_sigma", 0.0, "m", "std of a fix's error per horizontal axis"),
)
# Integer seeds (name, default, doc).
CURRENT_SEED = ("current_seed", 0, "seed of the current's Gauss-Markov noise")
NAV_SEED = ("nav_seed", 0, "seed of the position fixes' noise")


@dataclass(frozen=True)
class CurrentSpec:
    speed: float = 0.0
    direction: float = 0.0
    speed_sigma: float = 0.0
    direction_sigma: float = 0.0
    tau: float = 600.0
    seed: int = 0

    @property
    def varying(self) -> bool:
        return self.speed_sigma > 0.0 or self.direction_sigma > 0.0

    @property
    def active(self) -> bool:
        return self.speed != 0.0 or self.varying


@dataclass(frozen=True)
class NavSpec:
    fix_period: float = 0.0
    fix_sigma: float = 0.0
    seed: int = 0

    @property
    def active(self) -> bool:
        return self.fix_period > 0.0


def current_spec(v: Mapping[str, object]) -> CurrentSpec:
    spec = CurrentSpec(float(v.get("current_speed", 0.0)), float(v.get("current_direction", 0.0)),
                       float(v.get("current_speed_sigma", 0.0)), float(v.get("current_direction_sigma", 0.0)),
                       float(v.get("current_tau", 600.0)), int(v.get("current_seed", 0)))
    if spec.speed_sigma < 0.0 or spec.direction_sigma < 0.0 or not spec.tau > 0.0:
        raise ValueError(f"current: need sigmas >= 0 and current_tau > 0, got {spec}")
    return spec


def nav_spec(v: Mapping[str, object]) -> NavSpec:
    spec = NavSpec(float(v.get("nav_fix_period", 0.0)), float(v.get("nav_fix_sigma", 0.0)), int(v.get("nav_seed", 0)))
    if spec.fix_period < 0.0 or spec.fix_sigma < 0.0:
        raise ValueError(f"navigation: need nav_fix_period >= 0 and nav_fix_sigma >= 0, got {spec}")
    return spec


def normals(seed: int, index: int, n: int) -> np.ndarray:
    """n standard normals of stream (seed, index): reproducible, stateless."""
    return np.random.Generator(np.random.PCG64([int(seed) & 0xFFFFFFFF, int(index)])).standard_normal(n)


def current_vector(speed: float, direction: float) -> tuple[float, float, float]:
    """(north, east, down) velocity of the water, m/s."""
    return speed * math.cos(direction), speed * math.sin(direction), 0.0


def current_next(spec: CurrentSpec, speed: float, direction: float, k: int, h: float) -> tuple[float, float]:
    """(speed, direction) for step k + 1 from those of step k: exact Gauss-Markov discretisation."""
    if not spec.varying:
        return speed, direction
    a = math.exp(-h / spec.tau)
    w = normals(spec.seed, k, 2)
    q = math.sqrt(1.0 - a * a)
    return (spec.speed + (speed - spec.speed) * a + spec.speed_sigma * q * w[0],
            spec.direction + (direction - spec.direction) * a + spec.direction_sigma * q * w[1])


def fix_due(spec: NavSpec, t: float, j: int) -> bool:
    """A fix is due at t when t has reached j * period (to round-off of the step grid)."""
    return spec.active and t >= j * spec.fix_period - 1e-9 * max(1.0, spec.fix_period)


def fix(spec: NavSpec, p_true, t: float, j: int) -> tuple[np.ndarray, int]:
    """(the fix of p_true, the index of the next fix): noise of stream (seed, j)."""
    w = normals(spec.seed, j, 2) * spec.fix_sigma
    nav = np.array([p_true[0] + w[0], p_true[1] + w[1], p_true[2]], dtype=float)
    nxt = max(j + 1, int(math.floor(t / spec.fix_period + 1e-9)) + 1)
    return nav, nxt


def dead_reckon(nav: np.ndarray, R: np.ndarray, nu: np.ndarray, h: float) -> np.ndarray:
    """One Euler step of the estimate from the body velocity relative to the water."""
    return np.asarray(nav, dtype=float) + h * (R @ np.asarray(nu, dtype=float))
