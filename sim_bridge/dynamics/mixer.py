"""Rotor mixing of eq. (2) in terms of rotor thrusts, its exact inverse, and Omega_bar.

Eq. (2) writes the inputs as linear in ``Omega_i``; physically each rotor's thrust is
``T_i = k_f * Omega_i^2`` and its reaction torque ``kappa * T_i``, so we read eq. (2) with
``kappa_t * Omega_i -> T_i`` and ``kappa_d * Omega_i -> kappa * T_i`` (kappa = kappa_d/kappa_t
[m]).  Motor order and signs are exactly those of eq. (2)::

    u_z     =      T1 +   T2 +   T3 +   T4
    u_phi   = l (-T1 +   T2 +   T3 -   T4)
    u_theta = l ( T1 -   T2 +   T3 -   T4)
    u_psi   = k (-T1 -   T2 +   T3 +   T4)

In FLU body axes (x fwd, y left, z up; positive pitch = nose down) that places
motor 1 rear-right, 2 front-left, 3 rear-left, 4 front-right; 1 and 2 spin counter-clockwise
seen from above (reaction torque -z), 3 and 4 clockwise.  The net rotor angular velocity
about body +z is therefore ``Omega_bar = Omega1 + Omega2 - Omega3 - Omega4``, which is the
sign that makes eq. (1)'s ``-J_r theta' Omega_bar`` / ``+J_r phi' Omega_bar`` the gyroscopic
torque ``-omega x (J_r Omega_bar e_z)``.

The four rows are mutually orthogonal, so ``M^-1 = M^T diag(1/4, 1/(4l^2), 1/(4l^2), 1/(4k^2))``.
"""

from __future__ import annotations

import math

import numpy as np

from flightcore.jit import kernel
from flightcore.vehicle import P_ARM, P_KAPPA, P_KF, QuadrotorParams

SIGN_ROLL = np.array([-1.0, 1.0, 1.0, -1.0])
SIGN_PITCH = np.array([1.0, -1.0, 1.0, -1.0])
SIGN_YAW = np.array([-1.0, -1.0, 1.0, 1.0])
SIGN_SPIN = -SIGN_YAW   # +1: spins CCW seen from above (angular momentum along body +z)


def mixer_matrix(params: QuadrotorParams) -> np.ndarray:
    """Eq. (2) as a (4, 4) matrix M with ``[u_z, u_phi, u_theta, u_psi] = M @ T``."""
    l, k = params.arm_length_m, params.yaw_moment_coeff_m
    return np.vstack([np.ones(4), l * SIGN_ROLL, l * SIGN_PITCH, k * SIGN_YAW])


def inverse_mixer_matrix(params: QuadrotorParams) -> np.ndarray:
    """Exact inverse of :func:`mixer_matrix` (no saturation)."""
    l, k = params.arm_length_m, params.yaw_moment_coeff_m
    return mixer_matrix(params).T @ np.diag([0.25, 0.25 / l**2, 0.25 / l**2, 0.25 / k**2])


@kernel
def mix(thrust_n: np.ndarray, par: np.ndarray, out: np.ndarray) -> None:
    """Rotor thrusts (4,) -> [u_z (N), u_phi, u_theta, u_psi (N m)] into ``out`` (eq. 2)."""
    t1, t2, t3, t4 = thrust_n[0], thrust_n[1], thrust_n[2], thrust_n[3]
    l = par[P_ARM]
    out[0] = t1 + t2 + t3 + t4
    out[1] = l * (-t1 + t2 + t3 - t4)
    out[2] = l * (t1 - t2 + t3 - t4)
    out[3] = par[P_KAPPA] * (-t1 - t2 + t3 + t4)


@kernel
def unmix(u: np.ndarray, par: np.ndarray, out: np.ndarray) -> None:
    """Exact inverse of :func:`mix` (no saturation): [u_z, tau (3)] -> rotor thrusts (4,)."""
    a = 0.25 * u[0]
    r = 0.25 * u[1] / par[P_ARM]
    p = 0.25 * u[2] / par[P_ARM]
    y = 0.25 * u[3] / par[P_KAPPA]
    out[0] = a - r + p - y
    out[1] = a + r - p - y
    out[2] = a + r + p + y
    out[3] = a - r - p + y


@kernel
def omega_bar(thrust_n: np.ndarray, par: np.ndarray) -> float:
    """Net rotor speed about body +z [rad/s]: Omega1 + Omega2 - Omega3 - Omega4."""
    kf = par[P_KF]
    w = 0.0
    for i in range(4):
        t = thrust_n[i]
        om = math.sqrt(t / kf) if t > 0.0 else 0.0
        w += om if i < 2 else -om
    return w
