"""Desired paths p_d(gamma) and their first three gamma-derivatives (readable statement).

Every path is one flat float64 array `pp` (packed once at setup by path_build.py), first slot
the family code; the compiled kernels (path_kernels.py) evaluate the same array the same way.

- helix (section 7.1.2): [0, c1, c2, T, phi_d, z0].
- planar chain (line, circle, lawnmower): [code, z0, offset_along, offset_cross, n_pieces,
  pieces...], each piece (s0, length, x0, y0, psi0, k0, k1, kind, leg): a line (kappa = 0), an
  arc (kappa = k0) or a curvature transition (kappa from k0 to k1 along a smootherstep, so
  kappa is C^2 and p_d'' and p_d''' are continuous across joins, offsets included).  Heading
  psi from north clockwise; t = (cos psi, sin psi, 0), n = (-sin psi, cos psi, 0) (starboard).
  A vehicle offset (a along, d across) follows p_i(s) = p(s + a) + d n(s + a):
  p_i' = (1 - d k) t, p_i'' = -d k' t + (1 - d k) k n,
  p_i''' = [-d k'' - (1 - d k) k^2] t + [(1 - d k) k' - 2 d k k'] n.
- waypoints: [4, n_seg, breaks (n_seg + 1), coefficients (n_seg x 3 x 6, highest power
  first)]: a quintic spline by cumulative chord length, straight beyond the ends.
"""
from __future__ import annotations

import math

import numpy as np

from .params import PC1, PC2, PPHI, PT, PZ0

HELIX, LINE, CIRCLE, LAWNMOWER, WAYPOINTS = 0, 1, 2, 3, 4
FAMILIES = {"helix": HELIX, "line": LINE, "circle": CIRCLE, "lawnmower": LAWNMOWER, "waypoints": WAYPOINTS}
# Planar chain layout.
PL_Z0, PL_ALONG, PL_CROSS, PL_N, PL_PIECES = 1, 2, 3, 4, 5
PIECE = 9
(PS0, PLEN, PX0, PY0, PPSI0, PK0, PK1, PKIND, PLEG) = range(PIECE)
KIND_LINE, KIND_ARC, KIND_RAMP = 0, 1, 2
# Waypoint spline layout.
SP_N, SP_BREAKS = 1, 2
# 8-point Gauss-Legendre rule on [0, 1] for the positions along a curvature transition: psi
# is a degree-6 polynomial there, so cos/sin psi are smooth and the rule is exact to ~1e-14.
_GL_X, _GL_W = np.polynomial.legendre.leggauss(8)
GL_NODES = tuple(float(v) for v in 0.5 * (_GL_X + 1.0))
GL_WEIGHTS = tuple(float(v) for v in 0.5 * _GL_W)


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


# -- planar chains ------------------------------------------------------------------------

def smootherstep(t: float) -> tuple[float, float, float, float]:
    """S(t) = 10 t^3 - 15 t^4 + 6 t^5, its integral from 0 and its first two derivatives."""
    return (t ** 3 * (10.0 + t * (-15.0 + 6.0 * t)), t ** 4 * (2.5 + t * (-3.0 + t)),
            30.0 * t * t * (1.0 - t) ** 2, 60.0 * t * (1.0 - t) * (1.0 - 2.0 * t))


def piece_curvature(piece: np.ndarray, u: float) -> tuple[float, float, float, float]:
    """(psi, kappa, kappa', kappa'') at arc length u from the piece's start."""
    k0, k1, length, kind = piece[PK0], piece[PK1], piece[PLEN], piece[PKIND]
    if kind != KIND_RAMP:
        return piece[PPSI0] + k0 * u, k0, 0.0, 0.0
    dk = k1 - k0
    s, si, s1, s2 = smootherstep(u / length)
    return piece[PPSI0] + k0 * u + dk * length * si, k0 + dk * s, dk * s1 / length, dk * s2 / length ** 2


def piece_position(piece: np.ndarray, u: float) -> tuple[float, float]:
    """Horizontal position at arc length u: closed form on lines and arcs, quadrature on ramps."""
    x0, y0, psi0, k0 = piece[PX0], piece[PY0], piece[PPSI0], piece[PK0]
    if piece[PKIND] == KIND_LINE:
        return x0 + u * math.cos(psi0), y0 + u * math.sin(psi0)
    if piece[PKIND] == KIND_ARC:
        psi = psi0 + k0 * u
        return x0 + (math.sin(psi) - math.sin(psi0)) / k0, y0 - (math.cos(psi) - math.cos(psi0)) / k0
    x, y = x0, y0
    for node, weight in zip(GL_NODES, GL_WEIGHTS):
        psi = piece_curvature(piece, node * u)[0]
        x += weight * u * math.cos(psi)
        y += weight * u * math.sin(psi)
    return x, y


def piece_index(s: float, starts: np.ndarray) -> int:
    """The last piece starting at or before s (the first before the chain's start)."""
    return max(0, int(np.searchsorted(starts, s, side="right")) - 1)


def planar_pieces(pp: np.ndarray) -> np.ndarray:
    n = int(pp[PL_N])
    return pp[PL_PIECES:PL_PIECES + n * PIECE].reshape(n, PIECE)


def planar(gamma: float, pp: np.ndarray):
    pieces = planar_pieces(pp)
    d, s = pp[PL_CROSS], gamma + pp[PL_ALONG]
    piece = pieces[piece_index(s, pieces[:, PS0])]
    u = s - piece[PS0]
    psi, k, k1, k2 = piece_curvature(piece, u)
    x, y = piece_position(piece, u)
    t, n = np.array([math.cos(psi), math.sin(psi), 0.0]), np.array([-math.sin(psi), math.cos(psi), 0.0])
    g = 1.0 - d * k
    pd = np.array([x, y, pp[PL_Z0]]) + d * n
    pd1 = g * t
    pd2 = -d * k1 * t + g * k * n
    pd3 = (-d * k2 - g * k * k) * t + (g * k1 - 2.0 * d * k * k1) * n
    return pd, pd1, pd2, pd3


# -- waypoint spline -----------------------------------------------------------------------

def spline_parts(pp: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    n = int(pp[SP_N])
    breaks = pp[SP_BREAKS:SP_BREAKS + n + 1]
    coefs = pp[SP_BREAKS + n + 1:SP_BREAKS + n + 1 + 18 * n].reshape(n, 3, 6)
    return breaks, coefs


def _poly(c: np.ndarray, u: float) -> tuple[float, float, float, float]:
    """Horner: value and first three derivatives of sum c[j] u^(5 - j)."""
    v = d1 = d2 = d3 = 0.0
    for cj in c:  # d2, d3 accumulate the Taylor coefficients of order 2 and 3
        d3 = d3 * u + d2
        d2 = d2 * u + d1
        d1 = d1 * u + v
        v = v * u + cj
    return v, d1, d2, d3


def spline(gamma: float, pp: np.ndarray):
    breaks, coefs = spline_parts(pp)
    n = breaks.shape[0] - 1
    s = min(max(gamma, breaks[0]), breaks[n])
    i = min(piece_index(s, breaks), n - 1)
    u = s - breaks[i]
    vals = np.array([_poly(coefs[i, a], u) for a in range(3)])  # rows x, y, z; columns p, p', p''/2, p'''/6
    pd, pd1, pd2, pd3 = vals[:, 0], vals[:, 1], 2.0 * vals[:, 2], 6.0 * vals[:, 3]
    if gamma != s:  # straight beyond the ends, along the end tangent
        return pd + (gamma - s) * pd1, pd1, np.zeros(3), np.zeros(3)
    return pd, pd1, pd2, pd3


# -- every family ---------------------------------------------------------------------------

def path_point(gamma: float, pp: np.ndarray):
    """p_d(gamma), p_d', p_d'', p_d''' of the packed path pp."""
    code = pp[0]
    if code == HELIX:
        return helix(gamma, pp)
    if code == WAYPOINTS:
        return spline(gamma, pp)
    return planar(gamma, pp)


def path_leg(gamma: float, pp: np.ndarray) -> float:
    """Lawnmower leg (the turn after a leg counts with it) or spline segment at gamma; 0 otherwise."""
    code = pp[0]
    if code == WAYPOINTS:
        breaks, _ = spline_parts(pp)
        return float(min(piece_index(gamma, breaks), breaks.shape[0] - 2))
    if code == HELIX:
        return 0.0
    pieces = planar_pieces(pp)
    return float(pieces[piece_index(gamma + pp[PL_ALONG], pieces[:, PS0]), PLEG])


def cross_track(p: np.ndarray, gamma: float, pp: np.ndarray) -> float:
    """Signed horizontal offset of p from p_d(gamma) along the path's starboard normal."""
    pd, pd1, _, _ = path_point(gamma, pp)
    th = math.hypot(pd1[0], pd1[1])
    if th == 0.0:
        return 0.0
    return ((p[0] - pd[0]) * -pd1[1] + (p[1] - pd[1]) * pd1[0]) / th


def gamma_range(pp: np.ndarray, position: np.ndarray) -> tuple[float, float, int]:
    """A gamma interval sure to hold the closest path point, and a grid size for it."""
    code = pp[0]
    if code == WAYPOINTS:
        breaks, _ = spline_parts(pp)
        span = breaks[-1] - breaks[0]
        return breaks[0] - 0.5 * span, breaks[-1] + 0.5 * span, 8001
    pieces = planar_pieces(pp)
    last = pieces[-1]
    if code == CIRCLE:
        return -pp[PL_ALONG], 2.0 * math.pi / abs(last[PK0]) - pp[PL_ALONG], 4001
    dist = math.hypot(position[0] - pieces[0, PX0], position[1] - pieces[0, PY0])
    lo, hi = -dist - 1.0, last[PS0] + dist + 1.0
    return lo - pp[PL_ALONG], hi - pp[PL_ALONG], int(min(200001, max(4001, (hi - lo) * 4)))


def closest_gamma(position: np.ndarray, pp: np.ndarray) -> float:
    """Path parameter of the path point closest to `position` (global grid, then Newton).

    The paper does not give gamma_i(0); the closest point is the natural choice.
    """
    position = np.asarray(position, dtype=float)
    if pp[0] == HELIX:
        c2, period = pp[PC2], pp[PT]
        centre = (position[2] - pp[PZ0]) / c2 if c2 != 0.0 else 0.0
        grid = np.linspace(centre - 2.0 * period, centre + 2.0 * period, 4001)
        ang = 2.0 * math.pi / period * grid + pp[PPHI]  # the helix of `helix`, on the whole grid at once
        dist = ((pp[PC1] * np.cos(ang) - position[0]) ** 2 + (pp[PC1] * np.sin(ang) - position[1]) ** 2
                + (c2 * grid + pp[PZ0] - position[2]) ** 2)
    else:
        lo, hi, n = gamma_range(pp, position)
        grid = np.linspace(lo, hi, n)
        dist = np.array([np.sum((path_point(g, pp)[0] - position) ** 2) for g in grid])
    return _newton(float(grid[int(np.argmin(dist))]), position, pp)


def _newton(g: float, position: np.ndarray, pp: np.ndarray) -> float:
    for _ in range(50):  # Newton on d/dg |p_d(g) - p|^2 = 0
        pd, pd1, pd2, _ = path_point(g, pp)
        r = pd - position
        grad, hess = 2.0 * r @ pd1, 2.0 * (pd1 @ pd1 + r @ pd2)
        if hess <= 0.0:
            break
        step = grad / hess
        g -= step
        if abs(step) < 1e-12:
            break
    return g
