"""The helical paths of section 7.1.2 and their derivatives with respect to gamma."""
from __future__ import annotations

import math

import numpy as np

from .params import PC1, PC2, PPHI, PT, PZ0


def helix(gamma: float, pp: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """p_d(gamma) and its first three gamma-derivatives (the controller needs p_d''' for h3)."""
    c1, c2, w = pp[PC1], pp[PC2], 2.0 * math.pi / pp[PT]
    ang = w * gamma + pp[PPHI]
    c, s = math.cos(ang), math.sin(ang)
    pd = np.array([c1 * c, c1 * s, c2 * gamma + pp[PZ0]])
    pd1 = np.array([-c1 * w * s, c1 * w * c, c2])
    pd2 = np.array([-c1 * w * w * c, -c1 * w * w * s, 0.0])
    pd3 = np.array([c1 * w ** 3 * s, -c1 * w ** 3 * c, 0.0])
    return pd, pd1, pd2, pd3


def closest_gamma(position: np.ndarray, pp: np.ndarray) -> float:
    """Path parameter of the point of the helix closest to `position` (global, then Newton).

    The paper does not give gamma_i(0); the closest point is the natural choice.
    """
    position = np.asarray(position, dtype=float)
    c2, period = pp[PC2], pp[PT]
    centre = (position[2] - pp[PZ0]) / c2 if c2 != 0.0 else 0.0
    grid = np.linspace(centre - 2.0 * period, centre + 2.0 * period, 4001)
    ang = 2.0 * math.pi / period * grid + pp[PPHI]  # the helix of `helix`, on the whole grid at once
    dist = ((pp[PC1] * np.cos(ang) - position[0]) ** 2 + (pp[PC1] * np.sin(ang) - position[1]) ** 2
            + (c2 * grid + pp[PZ0] - position[2]) ** 2)
    g = float(grid[int(np.argmin(dist))])
    for _ in range(50):  # Newton on d/dg |p_d(g) - p|^2 = 0
        pd, pd1, pd2, _ = helix(g, pp)
        r = pd - position
        grad, hess = 2.0 * r @ pd1, 2.0 * (pd1 @ pd1 + r @ pd2)
        if hess <= 0.0:
            break
        step = grad / hess
        g -= step
        if abs(step) < 1e-12:
            break
    return g
