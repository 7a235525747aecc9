"""Underactuated AUV, paper eqs. (7.1)-(7.2), as pure functions.

State x (13): p (3, NED position, m), q (4, unit quaternion w,x,y,z body->NED),
nu (3, body linear velocity, m/s), omega (3, body angular velocity, rad/s).
Inputs: u1 surge force (N) through B1 = (1,0,0); u2 body torques (N m) through B2 = I.
M = diag(m11, m22, m33), J = diag(j11, j22, j33) include added mass and inertia.
"""
from __future__ import annotations

import math

import numpy as np

from .params import (VB, VJ1, VJ2, VJ3, VKPP, VM1, VM2, VM3, VMQQ, VMUW, VNRR, VNUV,
                     VW, VXUU, VYUV, VYVV, VZB, VZUW, VZWW)

N_STATE = 13


def quat_to_rot(q: np.ndarray) -> np.ndarray:
    w, x, y, z = q[0], q[1], q[2], q[3]
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def euler_to_quat(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """ZYX (yaw-pitch-roll) Euler angles to quaternion."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return np.array([cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
                     cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy])


def rot_to_euler(R: np.ndarray) -> tuple[float, float, float]:
    """Roll, pitch, yaw (ZYX convention) of a rotation body->NED."""
    pitch = -math.asin(min(1.0, max(-1.0, R[2, 0])))
    return math.atan2(R[2, 1], R[2, 2]), pitch, math.atan2(R[1, 0], R[0, 0])


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


def matvec(A: np.ndarray, b: np.ndarray) -> np.ndarray:
    """A b for 3x3 A (explicit: numba's @ would need BLAS)."""
    return np.array([A[0, 0] * b[0] + A[0, 1] * b[1] + A[0, 2] * b[2],
                     A[1, 0] * b[0] + A[1, 1] * b[1] + A[1, 2] * b[2],
                     A[2, 0] * b[0] + A[2, 1] * b[1] + A[2, 2] * b[2]])


def matTvec(A: np.ndarray, b: np.ndarray) -> np.ndarray:
    """A^T b for 3x3 A."""
    return np.array([A[0, 0] * b[0] + A[1, 0] * b[1] + A[2, 0] * b[2],
                     A[0, 1] * b[0] + A[1, 1] * b[1] + A[2, 1] * b[2],
                     A[0, 2] * b[0] + A[1, 2] * b[1] + A[2, 2] * b[2]])


def skew(a: np.ndarray) -> np.ndarray:
    """S(a) of the paper: S(a) b = a x b."""
    return np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])


def f_nu(nu: np.ndarray, R: np.ndarray, vp: np.ndarray) -> np.ndarray:
    """Hydrodynamic drag and lift plus net weight-buoyancy force, in {B} (N)."""
    u, v, w = nu[0], nu[1], nu[2]
    net_down = vp[VW] - vp[VB]  # along NED z
    return np.array([
        vp[VXUU] * abs(u) * u + R[2, 0] * net_down,
        vp[VYVV] * abs(v) * v + vp[VYUV] * u * v + R[2, 1] * net_down,
        vp[VZWW] * abs(w) * w + vp[VZUW] * u * w + R[2, 2] * net_down,
    ])


def f_nu_rate(nu: np.ndarray, nu_dot: np.ndarray, R: np.ndarray, w_body: np.ndarray,
              vp: np.ndarray) -> np.ndarray:
    """d/dt f_nu along a motion with velocity rate nu_dot and R_dot = R S(w_body)."""
    u, v, w = nu[0], nu[1], nu[2]
    du, dv, dw = nu_dot[0], nu_dot[1], nu_dot[2]
    net_down = vp[VW] - vp[VB]
    g_body = np.array([R[2, 0] * net_down, R[2, 1] * net_down, R[2, 2] * net_down])
    g_rate = -cross(w_body, g_body)  # d/dt R^T g = -S(w) R^T g
    return np.array([
        2.0 * vp[VXUU] * abs(u) * du + g_rate[0],
        (2.0 * vp[VYVV] * abs(v) + vp[VYUV] * u) * dv + vp[VYUV] * v * du + g_rate[1],
        (2.0 * vp[VZWW] * abs(w) + vp[VZUW] * u) * dw + vp[VZUW] * w * du + g_rate[2],
    ])


def f_omega(nu: np.ndarray, omega: np.ndarray, R: np.ndarray, vp: np.ndarray) -> np.ndarray:
    """Rigid-body gyroscopic, hydrodynamic and restoring moments, in {B} (N m)."""
    u, v, w = nu[0], nu[1], nu[2]
    p, q, r = omega[0], omega[1], omega[2]
    jw = np.array([vp[VJ1] * p, vp[VJ2] * q, vp[VJ3] * r])
    gyro = -cross(omega, jw)
    # Buoyancy acts up (-z in NED) at r_b = (0, 0, z_b); its moment about the CG.
    fb = np.array([-R[2, 0] * vp[VB], -R[2, 1] * vp[VB], -R[2, 2] * vp[VB]])
    rb = np.array([0.0, 0.0, vp[VZB]])
    restoring = cross(rb, fb)
    return np.array([
        gyro[0] + vp[VKPP] * abs(p) * p + restoring[0],
        gyro[1] + vp[VMQQ] * abs(q) * q + vp[VMUW] * u * w + restoring[1],
        gyro[2] + vp[VNRR] * abs(r) * r + vp[VNUV] * u * v + restoring[2],
    ])


def nu_dot(nu: np.ndarray, omega: np.ndarray, R: np.ndarray, u1: float, vp: np.ndarray) -> np.ndarray:
    """(7.2a): M nu_dot = -S(omega) M nu + f_nu + B1 u1."""
    mnu = np.array([vp[VM1] * nu[0], vp[VM2] * nu[1], vp[VM3] * nu[2]])
    rhs = -cross(omega, mnu) + f_nu(nu, R, vp)
    rhs[0] += u1
    return np.array([rhs[0] / vp[VM1], rhs[1] / vp[VM2], rhs[2] / vp[VM3]])


def vehicle_rhs(x: np.ndarray, u1: float, u2: np.ndarray, vp: np.ndarray, current=(0.0, 0.0, 0.0)) -> np.ndarray:
    """dx/dt of (7.1)-(7.2); the quaternion obeys q_dot = q (x) (0, omega) / 2.

    nu is the velocity relative to the water; with an irrotational current v_c (NED, m/s,
    constant over the step) M nu_r' + C nu_r + D nu_r + g = tau holds unchanged and only
    p' = R nu_r + v_c sees it (Fossen 2011, 10.3)."""
    q = x[3:7]
    nu = x[7:10]
    om = x[10:13]
    R = quat_to_rot(q)
    dx = np.empty(N_STATE)
    dx[0:3] = matvec(R, nu) + np.asarray(current, dtype=float)
    dx[3] = -0.5 * (q[1] * om[0] + q[2] * om[1] + q[3] * om[2])
    dx[4] = 0.5 * (q[0] * om[0] + q[2] * om[2] - q[3] * om[1])
    dx[5] = 0.5 * (q[0] * om[1] + q[3] * om[0] - q[1] * om[2])
    dx[6] = 0.5 * (q[0] * om[2] + q[1] * om[1] - q[2] * om[0])
    dx[7:10] = nu_dot(nu, om, R, u1, vp)
    torque = f_omega(nu, om, R, vp) + u2
    dx[10] = torque[0] / vp[VJ1]
    dx[11] = torque[1] / vp[VJ2]
    dx[12] = torque[2] / vp[VJ3]
    return dx
