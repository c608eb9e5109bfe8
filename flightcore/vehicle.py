"""F450-class quadrotor parameters for the eq. (1) plant (SI units in every name).

Paper values (section V): ``mass_kg``, ``inertia_kg_m2``, ``arm_length_m``, ``gravity_m_s2``.
Everything else is what a real F450 has and the paper leaves out; the source or reasoning
for each value is in ``docs/notes/dynamics.md`` and repeated briefly next to the field.

``to_array()`` packs the parameters into a flat float64 vector for the numba kernels; the
``P_*`` constants are the indices into it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

# Indices into QuadrotorParams.to_array().
P_MASS = 0
P_JX, P_JY, P_JZ = 1, 2, 3
P_ARM = 4
P_G = 5
P_KX, P_KY, P_KZ = 6, 7, 8            # translational drag [N s/m]
P_KPHI, P_KTHETA, P_KPSI = 9, 10, 11  # rotational drag [N m s^2] on rate*|rate|
P_JR = 12                             # rotor inertia [kg m^2]
P_KF = 13                             # thrust coefficient [N s^2]: T = k_f * Omega^2
P_KAPPA = 14                          # yaw moment per N of thrust [m] (kappa_d / kappa_t)
P_TMAX = 15                           # max thrust per motor [N]
P_TAU_M = 16                          # motor first-order time constant [s]
P_KWX, P_KWY, P_KWZ = 17, 18, 19      # linear rotational drag [N m s/rad] (PX4 SIH_KDW)
N_PARAMS = 20


@dataclass(frozen=True, slots=True)
class QuadrotorParams:
    """Rigid-body, rotor and aerodynamic parameters of one quadrotor.

    Attributes
    ----------
    mass_kg : float
        Take-off mass [kg]. Paper: 1.6.
    inertia_kg_m2 : tuple of 3 float
        Principal inertia (J_x, J_y, J_z) about the FLU body axes [kg m^2].
        Paper: (0.0232, 0.0249, 0.0342).
    arm_length_m : float
        ``l`` of eq. (2): the moment arm of each rotor thrust about the roll and pitch axes
        [m]. Paper: 0.2 (used as in eq. (2), i.e. as the lever arm, like PX4 SIH's
        ``SIH_L_ROLL``).
    gravity_m_s2 : float
        [m/s^2]. Paper: 9.8.
    drag_trans_n_s_m : tuple of 3 float
        Linear translational drag k_x, k_y, k_z of eq. (1) [N s/m], ENU axes.
    drag_rot_n_m_s2 : tuple of 3 float
        Rotational drag k_phi, k_theta, k_psi acting on ``rate*|rate|`` [N m s^2].
    rotor_inertia_kg_m2 : float
        J_r of eq. (1): propeller + motor bell about the spin axis [kg m^2].
    thrust_coeff_n_s2 : float
        k_f in ``T_i = k_f * Omega_i^2`` [N s^2]; gives rotor speeds for Omega_bar.
    yaw_moment_coeff_m : float
        kappa_d / kappa_t of eq. (2): reaction yaw torque per N of rotor thrust [m].
    max_thrust_per_motor_n : float
        Per-motor thrust limit T_max [N].
    motor_time_constant_s : float
        First-order lag from commanded to actual rotor thrust [s].
    drag_rot_lin_n_m_s : tuple of 3 float
        Linear rotational drag on the body rates [N m s/rad] (PX4 SIH's ``SIH_KDW``); used
        only by the rigid-body plant of the ``px4`` inner loop (default 0).
    """

    mass_kg: float = 1.6
    inertia_kg_m2: tuple[float, float, float] = (0.0232, 0.0249, 0.0342)
    arm_length_m: float = 0.2
    gravity_m_s2: float = 9.8
    # ~2.5 N at 10 m/s: order-of-magnitude F450 estimate (PX4 SIH default KDV = 1.0 N s/m
    # for a 1 kg vehicle is deliberately heavy); see docs/notes/dynamics.md.
    drag_trans_n_s_m: tuple[float, float, float] = (0.25, 0.25, 0.25)
    drag_rot_n_m_s2: tuple[float, float, float] = (3.0e-3, 3.0e-3, 5.0e-3)
    rotor_inertia_kg_m2: float = 5.0e-5       # 10x4.5 prop (~13 g) + 2212 bell
    thrust_coeff_n_s2: float = 1.42e-5        # C_T rho D^4 / (4 pi^2), C_T ~ 0.11, D = 0.254 m
    yaw_moment_coeff_m: float = 0.016         # C_Q D / C_T for a 10x4.5 (C_P ~ 0.045)
    max_thrust_per_motor_n: float = 8.0       # 2212/920kV + 10x4.5 on 3S (docs/notes/dynamics.md)
    motor_time_constant_s: float = 0.03       # 10-inch prop spin-up; PX4 SIH_T_TAU = 0.05
    drag_rot_lin_n_m_s: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        def positive(name: str, value: float) -> None:
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"{name}: must be a finite number > 0 (got {value!r})")

        def nonneg(name: str, value: float) -> None:
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"{name}: must be a finite number >= 0 (got {value!r})")

        for name in ("mass_kg", "arm_length_m", "gravity_m_s2", "thrust_coeff_n_s2",
                     "yaw_moment_coeff_m", "max_thrust_per_motor_n", "motor_time_constant_s"):
            positive(name, getattr(self, name))
        nonneg("rotor_inertia_kg_m2", self.rotor_inertia_kg_m2)
        for name in ("inertia_kg_m2", "drag_trans_n_s_m", "drag_rot_n_m_s2",
                     "drag_rot_lin_n_m_s"):
            vec = getattr(self, name)
            if len(vec) != 3:
                raise ValueError(f"{name}: must have 3 elements (got {len(vec)})")
            for k, v in enumerate(vec):
                (positive if name == "inertia_kg_m2" else nonneg)(f"{name}[{k}]", float(v))
        if 4.0 * self.max_thrust_per_motor_n <= self.mass_kg * self.gravity_m_s2:
            raise ValueError("max_thrust_per_motor_n: 4 motors cannot lift the vehicle "
                             f"(4*{self.max_thrust_per_motor_n} N <= m*g)")

    # --- derived quantities ------------------------------------------------------------
    @property
    def hover_thrust_per_motor_n(self) -> float:
        """Thrust of each motor in level hover, m*g/4 [N]."""
        return self.mass_kg * self.gravity_m_s2 / 4.0

    @property
    def hover_throttle(self) -> float:
        """Hover thrust as a fraction of full thrust (compare PX4 ``MPC_THR_HOVER`` = 0.5)."""
        return self.hover_thrust_per_motor_n / self.max_thrust_per_motor_n

    @property
    def max_yaw_torque_at_hover_n_m(self) -> float:
        """Largest |yaw torque| reachable while keeping collective = m*g and zero roll/pitch [N m].

        Yaw needs one diagonal pair up by dT and the other down by dT; the pair going down
        hits 0 first when T_hover < T_max - T_hover: ``4 * kappa * min(T_h, T_max - T_h)``.
        """
        t_h = self.hover_thrust_per_motor_n
        return 4.0 * self.yaw_moment_coeff_m * min(t_h, self.max_thrust_per_motor_n - t_h)

    def to_array(self) -> np.ndarray:
        """Pack into a float64 vector indexed by the ``P_*`` constants (for numba)."""
        out = np.zeros(N_PARAMS)
        out[P_MASS] = self.mass_kg
        out[P_JX:P_JZ + 1] = self.inertia_kg_m2
        out[P_ARM] = self.arm_length_m
        out[P_G] = self.gravity_m_s2
        out[P_KX:P_KZ + 1] = self.drag_trans_n_s_m
        out[P_KPHI:P_KPSI + 1] = self.drag_rot_n_m_s2
        out[P_JR] = self.rotor_inertia_kg_m2
        out[P_KF] = self.thrust_coeff_n_s2
        out[P_KAPPA] = self.yaw_moment_coeff_m
        out[P_TMAX] = self.max_thrust_per_motor_n
        out[P_TAU_M] = self.motor_time_constant_s
        out[P_KWX:P_KWZ + 1] = self.drag_rot_lin_n_m_s
        return out
