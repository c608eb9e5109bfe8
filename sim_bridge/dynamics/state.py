"""Plant state of one quadrotor and its packed 16-wide float64 row for the numba kernels.

Row layout (``STATE_WIDTH = 16``)::

    [0:3]   pos_enu_m          [m; ENU world]
    [3:6]   vel_enu_m_s        [m/s; ENU world]
    [6:9]   euler_rad          roll, pitch, yaw [rad; Z-Y-X, body FLU in ENU, yaw from East CCW]
    [9:12]  euler_rate_rad_s   d/dt of euler_rad [rad/s] (eq. (1) integrates these directly)
    [12:16] motor_thrust_n     actual rotor thrusts T_1..T_4 [N], motor order of eq. (2)

The ``landed`` flag and the time are not in the row (the Fleet keeps them alongside).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

POS = slice(0, 3)
VEL = slice(3, 6)
EUL = slice(6, 9)
EUL_RATE = slice(9, 12)
MOTOR = slice(12, 16)
STATE_WIDTH = 16

# Scalar indices for numba code (slices are not constants there).
I_X, I_Y, I_Z = 0, 1, 2
I_VX, I_VY, I_VZ = 3, 4, 5
I_PHI, I_THETA, I_PSI = 6, 7, 8
I_P, I_Q, I_R = 9, 10, 11
I_T1 = 12


@dataclass(frozen=True, slots=True)
class VehicleState:
    """Snapshot of one vehicle.

    Attributes
    ----------
    t_s : float
        Simulation time [s].
    pos_enu_m : np.ndarray
        (3,) position [m; ENU world].
    vel_enu_m_s : np.ndarray
        (3,) velocity [m/s; ENU world].
    euler_rad : np.ndarray
        (3,) roll, pitch, yaw [rad; Z-Y-X Euler of body FLU in ENU, yaw from East CCW].
    euler_rate_rad_s : np.ndarray
        (3,) Euler-angle rates [rad/s] (the paper's omega = [phi', theta', psi']).
    motor_thrust_n : np.ndarray
        (4,) actual rotor thrusts [N], order of eq. (2).
    landed : bool
        On the ground with thrust below weight.
    """

    t_s: float
    pos_enu_m: np.ndarray
    vel_enu_m_s: np.ndarray
    euler_rad: np.ndarray
    euler_rate_rad_s: np.ndarray
    motor_thrust_n: np.ndarray
    landed: bool = False


def pack(state: VehicleState) -> np.ndarray:
    """VehicleState -> packed (16,) float64 row (time and ``landed`` are not packed)."""
    row = np.empty(STATE_WIDTH)
    row[POS] = state.pos_enu_m
    row[VEL] = state.vel_enu_m_s
    row[EUL] = state.euler_rad
    row[EUL_RATE] = state.euler_rate_rad_s
    row[MOTOR] = state.motor_thrust_n
    return row


def unpack(row: np.ndarray, t_s: float, landed: bool = False) -> VehicleState:
    """Packed (16,) row -> VehicleState (copies, so the snapshot does not alias the row)."""
    r = np.asarray(row, dtype=float)
    if r.shape != (STATE_WIDTH,):
        raise ValueError(f"state row must have shape ({STATE_WIDTH},), got {r.shape}")
    return VehicleState(
        t_s=float(t_s),
        pos_enu_m=r[POS].copy(),
        vel_enu_m_s=r[VEL].copy(),
        euler_rad=r[EUL].copy(),
        euler_rate_rad_s=r[EUL_RATE].copy(),
        motor_thrust_n=r[MOTOR].copy(),
        landed=bool(landed),
    )
